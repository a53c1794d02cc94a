"""An arm behind a link: the :class:`~agpt.hardware.base.ArmPose` contract over a serial line.

The controller moves the arm on hardware exactly as on the simulator (APPROACH to the grasp
pose, LIFT by ``lift_mm``, back down to place) when the lab's arm controller speaks this line
protocol on a serial port, a pty or anything pyserial opens (``socket://host:port`` too). ASCII,
one message per line (``\\n``), numbers in SI units (metres, metres per second), the quaternion
as w x y z:

arm -> host
    ``G x y z qw qx qy qz``
        the taught grasp pose (pads centred on the object); sent on ``H`` and once at start.
    ``P ack moving x y z qw qx qy qz``
        the end-effector pose, at 50 Hz or more (the emulator: 160 Hz). ``ack`` is the sequence
        number of the newest move target the arm has accepted (0: none yet), ``moving`` 1 while a
        move is in progress. A move is finished when ``ack`` equals the host's last ``seq`` and
        ``moving`` is 0.
    ``E seq reason``
        a move target refused (out of reach, not allowed); the host faults.

host -> arm
    ``H``
        hello: send ``G``.
    ``M seq x y z qw qx qy qz speed``
        move the end effector to the pose on a straight line at ``speed`` m/s; ``seq`` counts up
        from 1. A new target replaces the one in progress.
    ``S``
        stop where you are.

The host side (:class:`ArmLink`) reads on a thread of its own and keeps the newest pose, so
``read_pose()`` and ``is_moving()`` never block the control loop; ``move_to()`` queues one line,
which the same thread writes (a write that times out is tried again; five in a row, or any other
port error, and the link is gone). A port that fails raises
:class:`~agpt.hardware.errors.DeviceDisconnected` from ``read_pose()`` and ``is_moving()`` -- the
controller's next tick faults -- never from ``move_to()``; a pose older than ``stale_ms`` raises
:class:`~agpt.hardware.link.StaleState`.
"""

from __future__ import annotations

import collections
import contextlib
import threading
import time
from typing import Any

import numpy as np

from agpt.hardware.base import ArmPose, Pose
from agpt.hardware.errors import DeviceDisconnected, DeviceTimeout, HardwareError, port_label
from agpt.hardware.link import StaleState


def format_pose(p: Pose) -> str:
    x, y, z = (float(v) for v in p.position_m)
    qw, qx, qy, qz = (float(v) for v in p.quat_wxyz)
    return f"{x:.6f} {y:.6f} {z:.6f} {qw:.6f} {qx:.6f} {qy:.6f} {qz:.6f}"


def parse_pose(fields: list[str], t_s: float) -> Pose:
    v = [float(f) for f in fields[:7]]
    if len(v) != 7 or not all(np.isfinite(v)):
        raise ValueError(f"a pose needs 7 finite numbers, got {fields!r}")
    return Pose(t_s=t_s, position_m=np.array(v[:3]), quat_wxyz=np.array(v[3:7]))


class ArmLink(ArmPose):
    """The host end of the arm link (see the module docstring for the protocol)."""

    def __init__(
        self,
        port: str | Any,
        *,
        baudrate: int = 115200,
        stale_ms: float = 300.0,
        connect_timeout_s: float = 3.0,
        clock: Any = time.monotonic,
    ) -> None:
        self.port = port
        self.baudrate = baudrate
        self.stale_ms = stale_ms
        self.connect_timeout_s = connect_timeout_s
        self._clock = clock
        self._serial: Any = None
        self._owns_serial = False
        self._pose: Pose | None = None
        self._pose_t = 0.0
        self._grasp: Pose | None = None
        self._ack = 0
        self._moving = False
        self._seq = 0
        self._outbox: collections.deque[str] = collections.deque()
        self.write_timeouts = 0  # writes that timed out and were tried again
        self._timeouts_in_a_row = 0
        self._got = threading.Condition()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.error: HardwareError | None = None
        self.refused: list[str] = []
        self.lines = 0
        self.bad_lines = 0

    @property
    def port_name(self) -> str:
        """The port as a user named it (the path, or the serial object's own name)."""
        return port_label(self.port)

    # -- lifecycle --

    def connect(self) -> None:
        if self._thread is not None:
            return
        if isinstance(self.port, str):
            from agpt.hardware.tactile import open_serial

            self._serial = open_serial(self.port, self.baudrate, 0.02, 0.1)
            self._owns_serial = True
        else:
            self._serial, self._owns_serial = self.port, False
        self.error = None
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="arm-link", daemon=True)
        self._thread.start()
        self._send("H")
        deadline = time.monotonic() + self.connect_timeout_s
        with self._got:
            while self._grasp is None or self._pose is None:
                remaining = deadline - time.monotonic()
                if self.error is not None:
                    raise self.error
                if remaining <= 0:
                    self.disconnect()
                    raise DeviceTimeout(
                        f"arm link {self.port_name}: no grasp pose and pose report within "
                        f"{self.connect_timeout_s:g} s"
                    )
                self._got.wait(min(remaining, 0.2))
                if self._grasp is None:
                    self._send("H")

    def disconnect(self) -> None:
        if self._thread is not None and self.error is None:
            self._send("S")  # leave the arm where it is (written before the thread ends)
        self._stop.set()
        thread, self._thread = self._thread, None
        if thread is not None:
            thread.join(timeout=2.0)
        if self._serial is not None and self._owns_serial:
            with contextlib.suppress(Exception):
                self._serial.close()
        self._serial = None

    # -- the contract --

    def grasp_pose(self, offset_mm: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> Pose:
        """The taught grasp pose the arm reported, plus ``offset_mm`` (base frame)."""
        if self._grasp is None:
            raise HardwareError(f"arm link {self.port_name}: no grasp pose (not connected)")
        g = self._grasp
        return Pose(
            t_s=self._clock(),
            position_m=g.position_m + np.asarray(offset_mm) / 1000.0,
            quat_wxyz=g.quat_wxyz.copy(),
        )

    def read_pose(self) -> Pose:
        if self.error is not None:
            raise self.error
        pose = self._pose
        if pose is None:
            raise HardwareError(f"arm link {self.port_name}: no pose yet (not connected)")
        age_ms = (self._clock() - self._pose_t) * 1000.0
        if age_ms > self.stale_ms:
            raise StaleState(
                f"arm link {self.port_name}: pose {age_ms:.0f} ms old (limit {self.stale_ms:g})"
            )
        return pose

    def move_to(self, target: Pose, speed_m_s: float) -> None:
        if speed_m_s <= 0:
            raise ValueError(f"speed_m_s={speed_m_s} must be > 0")
        self._seq += 1
        self._send(f"M {self._seq} {format_pose(target)} {speed_m_s:.6f}")

    def is_moving(self) -> bool:
        if self.error is not None:
            raise self.error
        return self._ack < self._seq or self._moving

    def stop(self) -> None:
        self._send("S")

    # -- I/O --

    def _send(self, line: str) -> None:
        """Queue ``line`` for the link's thread (never blocks, never raises)."""
        self._outbox.append(line)

    def _flush_outbox(self, ser: Any) -> bool:
        """Write the queued lines; False when the port is gone (``self.error`` set)."""
        import serial

        while self._outbox:
            line = self._outbox[0]
            try:
                ser.write((line + "\n").encode("ascii"))
            except serial.SerialTimeoutException as exc:
                self.write_timeouts += 1
                self._timeouts_in_a_row += 1
                if self._timeouts_in_a_row < 5:
                    return True  # the arm controller is slow to read: again next time
                self._fail(exc)
                return False
            except Exception as exc:  # termios.error, OSError, SerialException
                self._fail(exc)
                return False
            self._timeouts_in_a_row = 0
            self._outbox.popleft()
        return True

    def _fail(self, exc: BaseException) -> None:
        self.error = DeviceDisconnected(
            f"arm link {self.port_name} failed ({type(exc).__name__}: {exc})",
            self.port_name,
            "arm",
        )
        with self._got:
            self._got.notify_all()

    def _run(self) -> None:
        ser = self._serial
        buf = bytearray()
        errors = 0
        while True:
            if not self._flush_outbox(ser):
                return
            if self._stop.is_set():
                return
            try:
                waiting = int(getattr(ser, "in_waiting", 0))
                data = ser.read(min(max(waiting, 1), 4096))
            except Exception as exc:
                errors += 1
                if errors >= 3:
                    self._fail(exc)
                    return
                self._stop.wait(0.02)
                continue
            errors = 0
            if not data:
                continue
            buf += data
            while True:
                end = buf.find(b"\n")
                if end < 0:
                    if len(buf) > 4096:
                        buf.clear()  # no line ending in sight: garbage
                    break
                line = bytes(buf[:end]).decode("ascii", "replace").strip()
                del buf[: end + 1]
                if line:
                    self._handle(line)

    def _handle(self, line: str) -> None:
        parts = line.split()
        t = self._clock()
        try:
            kind = parts[0]
            if kind == "P":
                ack, moving = int(parts[1]), parts[2] == "1"
                pose = parse_pose(parts[3:], t)
                self._ack, self._moving = ack, moving
                self._pose, self._pose_t = pose, t
            elif kind == "G":
                self._grasp = parse_pose(parts[1:], t)
            elif kind == "E":
                self.refused.append(line)
                self.error = HardwareError(f"arm refused a target: {line[2:]}")
            else:
                raise ValueError(kind)
        except (ValueError, IndexError):
            self.bad_lines += 1
            return
        self.lines += 1
        if kind != "P" or self.lines < 8:
            with self._got:
                self._got.notify_all()
