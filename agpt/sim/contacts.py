"""Which contacts of MuJoCo's contact list are pad taxels touching the object.

The world maps the contact list to taxels once per change of the list (geoms, efc rows), not once
per frame: during a hold it stays the same for seconds.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

F64 = npt.NDArray[np.float64]
_XYZ = np.arange(3)


@dataclass(frozen=True, slots=True)
class ContactMap:
    """Which contacts of one contact list are pad taxels on the object, as index arrays."""

    on_table: bool  # an active object-table contact
    idx: npt.NDArray[np.intp]  # contacts: taxel on the object, active
    rows: npt.NDArray[np.intp]  # (k, 3) their efc rows (elliptic cones: contact-frame force)
    taxel: npt.NDArray[np.intp]  # 0..31
    sign: F64  # (k, 1): +1 when the object is geom1 (the contact force is the object's on the pad)
    pad_xyz: npt.NDArray[np.intp]  # (k * 3,) bins pad * 3 + axis, for the per-pad sums
    # The usual case: the taxel contacts are consecutive, and so are their efc rows. Then the
    # force and frame arrays are read through slices (views) instead of gathers.
    contacts: slice | None = None
    efc_rows: slice | None = None


def empty_contact_map() -> ContactMap:
    """The map of a contact list with no taxel contact."""
    return ContactMap(
        False,
        np.zeros(0, np.intp),
        np.zeros((0, 3), np.intp),
        np.zeros(0, np.intp),
        np.zeros((0, 1)),
        np.zeros(0, np.intp),
    )


def map_contacts(
    geom: npt.NDArray[np.int32],
    adr: npt.NDArray[np.int32],
    obj: int,
    table: int,
    taxel_of: list[int],
    taxels_per_pad: int,
) -> ContactMap:
    """Index arrays for the active taxel-object contacts of the present contact list.

    ``geom``/``adr``: the contacts' geom pairs and efc addresses; ``obj``, ``table``: those geoms'
    ids; ``taxel_of``: the taxel index (0..31 on our pads) of each geom, -1 for geoms that are no
    taxel; ``taxels_per_pad``: the pad profile's, so that a taxel index names its pad.
    """
    on_table = False
    idx: list[int] = []
    taxel: list[int] = []
    sign: list[float] = []
    for i, ((g1, g2), a) in enumerate(zip(geom.tolist(), adr.tolist(), strict=True)):
        if a < 0:
            continue  # not a constraint (excluded, or outside the margin)
        if g1 == obj:
            other, s = g2, 1.0
        elif g2 == obj:
            other, s = g1, -1.0
        else:
            continue
        if other == table:
            on_table = True
        t = taxel_of[other]
        if t >= 0:
            idx.append(i)
            taxel.append(t)
            sign.append(s)
    ix = np.array(idx, dtype=np.intp)
    tx = np.array(taxel, dtype=np.intp)
    rows = adr[ix].astype(np.intp)[:, None] + _XYZ
    contacts = efc_rows = None
    k = len(idx)
    if k and idx == list(range(idx[0], idx[0] + k)):
        r0 = int(rows[0, 0])
        if np.array_equal(rows.reshape(-1), np.arange(r0, r0 + 3 * k)):
            contacts, efc_rows = slice(idx[0], idx[0] + k), slice(r0, r0 + 3 * k)
    return ContactMap(
        on_table=on_table,
        idx=ix,
        rows=rows,
        taxel=tx,
        sign=np.array(sign)[:, None],
        pad_xyz=((tx // taxels_per_pad)[:, None] * 3 + _XYZ).reshape(-1),
        contacts=contacts,
        efc_rows=efc_rows,
    )
