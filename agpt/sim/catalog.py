"""Object catalog: TOML files of graspable objects, loaded and validated (docs/simulator.md).

One TOML table per object::

    [wine_bottle]
    shape = "cylinder"            # "cylinder" | "box"
    size_mm = [48.0, 150.0]       # cylinder [diameter, height]; box [x, y, z], x = grip axis
    mass_g = 130.0                # empty mass
    capacity_g = 110.0            # water it holds
    friction = 0.6                # Coulomb coefficient against the pad skin
    wall_stiffness_n_per_mm = 500.0
    crush_force_n = 8.0           # optional: squeeze that dents the wall (the force cap)

The shipped catalogs are package data: ``test_objects.toml`` (the paper's 7 test objects) and
``train_objects.toml`` (12 different training objects). :func:`load_objects` takes any file in the
format; every problem is reported with the file, the object, the field and the allowed range.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

from agpt.sim.validation import CatalogError, Choice, Field, Num, Vec, check_fields

GRAVITY_M_S2 = 9.81
#: Widest object (along the grip axis) that the 70 mm stroke opens around with clearance for
#: the taxel domes on both pads.
MAX_GRIP_WIDTH_MM = 64.0

_SCHEMA: dict[str, Field] = {
    "shape": Choice(("cylinder", "box")),
    "size_mm": Vec((2, 3), 5.0, 300.0),
    "mass_g": Num(1.0, 5000.0),
    "capacity_g": Num(0.0, 5000.0),
    "friction": Num(0.05, 2.0),
    "wall_stiffness_n_per_mm": Num(0.1, 10000.0),
    "crush_force_n": Num(0.1, 1000.0, required=False),
}

BUILTIN_CATALOGS = {"test": "test_objects.toml", "train": "train_objects.toml"}


@dataclass(frozen=True, slots=True)
class ObjectSpec:
    """One graspable object; units in the names (mm, g, N)."""

    name: str
    shape: str
    size_mm: tuple[float, ...]
    mass_g: float
    capacity_g: float
    friction: float
    wall_stiffness_n_per_mm: float
    crush_force_n: float | None = None

    @property
    def width_mm(self) -> float:
        """Extent along the grip axis (diameter for a cylinder)."""
        return self.size_mm[0]

    @property
    def height_mm(self) -> float:
        return self.size_mm[1] if self.shape == "cylinder" else self.size_mm[2]

    @property
    def full_mass_g(self) -> float:
        return self.mass_g + self.capacity_g

    def force_cap_n(self, max_force_n: float) -> float:
        """The largest squeeze allowed: the gripper's force cap, or the crush force if lower."""
        if self.crush_force_n is None:
            return max_force_n
        return min(max_force_n, self.crush_force_n)

    def holding_limit_g(self, max_force_n: float) -> float:
        """Physical limit: heaviest total mass held by two pads at the force cap, 2μF/g.

        Bounded by the full mass (water overflows past capacity_g). This is the number an
        evaluation compares a controller against: nothing can do better without crushing it.
        """
        coulomb_g = 2.0 * self.friction * self.force_cap_n(max_force_n) / GRAVITY_M_S2 * 1000.0
        return min(coulomb_g, self.full_mass_g)


def parse_objects(text: str, path: Path | str = "<string>") -> dict[str, ObjectSpec]:
    """Parse and validate catalog TOML text; ``path`` only names the source in errors."""
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise CatalogError(f"{path}: not valid TOML: {exc}") from exc
    if not raw:
        raise CatalogError(f"{path}: no objects (expected one [table] per object)")
    out: dict[str, ObjectSpec] = {}
    for name, table in raw.items():
        if not isinstance(table, dict):
            raise CatalogError(f"{path}: '{name}' is not a table (expected [{name}] with fields)")
        v = check_fields(table, _SCHEMA, path=path, kind="object", name=name, error=CatalogError)
        size: tuple[float, ...] = v["size_mm"]
        want = 2 if v["shape"] == "cylinder" else 3
        if len(size) != want:
            layout = "[diameter, height]" if want == 2 else "[x, y, z]"
            raise CatalogError(
                f"{path}: object '{name}': field 'size_mm' = {list(size)} must have {want} numbers "
                f"{layout} for shape {v['shape']!r}"
            )
        if size[0] > MAX_GRIP_WIDTH_MM:
            raise CatalogError(
                f"{path}: object '{name}': field 'size_mm[0]' (width along the grip axis) = "
                f"{size[0]:g} outside allowed range 5..{MAX_GRIP_WIDTH_MM:g} (70 mm stroke less "
                "clearance)"
            )
        out[name] = ObjectSpec(name=name, **v)
    return out


def load_objects(path: Path | str) -> dict[str, ObjectSpec]:
    """Load any catalog file in the format above; raises :class:`CatalogError` on bad input."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise CatalogError(f"{p}: cannot read object catalog: {exc}") from exc
    return parse_objects(text, p)


def load_builtin_objects(which: str) -> dict[str, ObjectSpec]:
    """One of the shipped catalogs: ``"test"`` (paper, 7 objects) or ``"train"`` (12 objects)."""
    if which not in BUILTIN_CATALOGS:
        raise CatalogError(f"unknown built-in catalog {which!r} (allowed: 'test' | 'train')")
    res = resources.files("agpt.sim").joinpath("objects", BUILTIN_CATALOGS[which])
    return parse_objects(res.read_text(encoding="utf-8"), f"agpt/sim/objects/{res.name}")


def resolve_objects(source: str | Path) -> dict[str, ObjectSpec]:
    """``"test"`` / ``"train"`` for a shipped catalog, anything else is a file path."""
    if isinstance(source, str) and source in BUILTIN_CATALOGS:
        return load_builtin_objects(source)
    return load_objects(source)


def find_object(source: str | Path, name: str) -> ObjectSpec:
    """One object by name from :func:`resolve_objects`; the error lists the known names."""
    catalog = resolve_objects(source)
    if name not in catalog:
        raise CatalogError(
            f"object {name!r} is not in the {source} catalog (known: {', '.join(sorted(catalog))})"
        )
    return catalog[name]


def cylinder_spec(
    *,
    diameter_mm: float = 50.0,
    height_mm: float = 100.0,
    mass_g: float = 100.0,
    capacity_g: float = 2000.0,
    friction: float = 0.5,
    wall_stiffness_n_per_mm: float = 20.0,
    crush_force_n: float | None = None,
    name: str = "cylinder",
) -> ObjectSpec:
    """An ad-hoc cylinder (tests, sweeps) with the same checks as a catalog entry."""
    if not 0.05 <= friction <= 2.0 or not math.isfinite(friction):
        raise CatalogError(f"object '{name}': field 'friction' = {friction} outside 0.05..2")
    return ObjectSpec(
        name=name,
        shape="cylinder",
        size_mm=(diameter_mm, height_mm),
        mass_g=mass_g,
        capacity_g=capacity_g,
        friction=friction,
        wall_stiffness_n_per_mm=wall_stiffness_n_per_mm,
        crush_force_n=crush_force_n,
    )
