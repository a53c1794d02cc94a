"""Pseudo-terminal plumbing for the emulated devices.

A :class:`PtyPair` is one emulated serial cable: the emulator holds the master side, the driver
opens the slave side's path (``/dev/pts/N``) with pyserial exactly as it would open
``/dev/ttyUSB0``, so the real driver code path -- termios settings, timeouts, ``read``/``write``
-- runs unchanged.

Linux details that shape this code:

* The slave is put in raw mode (``tty.setraw``) at creation: until pyserial opens it, the default
  line discipline would echo and translate bytes (CR/LF, ^C) and corrupt binary frames.
* The emulator keeps its own slave file descriptor open. Without it, a read on the master returns
  ``EIO`` whenever no client has the slave open (between test cases, after ``disconnect()``).
* The master is non-blocking and writes that do not fit the tty buffer are dropped and counted:
  like a UART with nobody listening, a streaming board must never stall because the host stopped
  reading.
"""

from __future__ import annotations

import contextlib
import errno
import os
import select
import threading
import tty
from collections.abc import Callable
from typing import Self

from agpt.hardware.emulated.faults import FaultInjector


class PtyPair:
    """One pseudo-terminal pair; ``path`` is the end a driver opens."""

    def __init__(self) -> None:
        self.master_fd, self._slave_fd = os.openpty()
        tty.setraw(self._slave_fd)
        os.set_blocking(self.master_fd, False)
        self.path = os.ttyname(self._slave_fd)
        self.bytes_dropped = 0
        self._closed = False

    @property
    def closed(self) -> bool:
        return self._closed

    def read(self, timeout_s: float, max_bytes: int = 4096) -> bytes:
        """Bytes the driver wrote, waiting at most ``timeout_s``; b"" when none (or closed)."""
        if self._closed:
            return b""
        try:
            ready, _, _ = select.select([self.master_fd], [], [], max(timeout_s, 0.0))
        except (OSError, ValueError):
            return b""
        if not ready:
            return b""
        try:
            return os.read(self.master_fd, max_bytes)
        except BlockingIOError:
            return b""
        except OSError as exc:
            if exc.errno == errno.EIO:  # no slave open: nothing to read
                return b""
            raise

    def write(self, data: bytes) -> int:
        """Send ``data`` to the driver; what does not fit the tty buffer is dropped and counted."""
        if self._closed:
            return 0
        sent = 0
        view = memoryview(data)
        while sent < len(data):
            try:
                n = os.write(self.master_fd, view[sent:])
            except BlockingIOError:
                break
            except OSError as exc:
                if exc.errno == errno.EIO:
                    break
                raise
            if n <= 0:
                break
            sent += n
        self.bytes_dropped += len(data) - sent
        return sent

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        for fd in (self.master_fd, self._slave_fd):
            with contextlib.suppress(OSError):
                os.close(fd)

    def __enter__(self) -> PtyPair:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class PtyBridge:
    """Two pty pairs joined by a thread, with a fault injector on the device-to-host direction.

    Lets a device that opens a tty path itself (pymodbus's serial server, a real device behind
    a USB adapter via ``socat``) be exercised with the same faults as our own emulators: the
    device opens ``device_path``, the driver opens ``host_path``. Faults act on the chunks the
    device writes (one Modbus reply is normally one chunk).
    """

    def __init__(
        self,
        injector: FaultInjector | None = None,
        on_device_bytes: Callable[[bytes], None] | None = None,
    ) -> None:
        self.host = PtyPair()
        self.device = PtyPair()
        self.injector = injector
        self._on_device_bytes = on_device_bytes
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="pty-bridge", daemon=True)
        self._thread.start()

    @property
    def host_path(self) -> str:
        return self.host.path

    @property
    def device_path(self) -> str:
        return self.device.path

    def _run(self) -> None:
        fds = [self.host.master_fd, self.device.master_fd]
        while not self._stop.is_set():
            try:
                ready, _, _ = select.select(fds, [], [], 0.05)
            except (OSError, ValueError):
                return
            if self.host.master_fd in ready:
                data = self.host.read(0.0)
                if data:
                    self.device.write(data)
            if self.device.master_fd in ready:
                data = self.device.read(0.0)
                if not data:
                    continue
                if self._on_device_bytes is not None:
                    self._on_device_bytes(data)
                if self.injector is None:
                    self.host.write(data)
                    continue
                out = self.injector.process(data)
                if out is None:
                    continue
                delay_s, payload = out
                if delay_s > 0 and self._stop.wait(delay_s):
                    return
                self.host.write(payload)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        self.host.close()
        self.device.close()

    def __enter__(self) -> PtyBridge:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class PtyDevice:
    """An emulated device on one pty, served by a thread of its own.

    ``path`` is what the driver opens; ``start()`` and ``close()`` (idempotent; also as a context
    manager) run and join the thread and close the pty. ``vanish()`` / ``reappear()`` pull the
    port and plug it in again as a new pty; the thread applies them between two reads or writes
    (:meth:`_apply_port_request`), so only a device whose ``_run`` calls that supports them
    while running. A subclass calls ``super().__init__()``, names its thread and implements
    ``_run``; ``_wake`` wakes a thread that waits for something other than its port.
    """

    thread_name = "pty-device"

    def __init__(self) -> None:
        self._pty = PtyPair()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._port_request: tuple[str, threading.Event] | None = None

    @property
    def path(self) -> str:
        return self._pty.path

    def vanish(self) -> None:
        """The port goes away (a USB adapter pulled): the host's open port fails with EIO.
        Done by the emulator's own thread (a descriptor closed under a reading thread could be
        reused by the next pty)."""
        self._port_change("vanish")

    def reappear(self) -> str:
        """The port comes back (plugged in again), as a new pty; returns its path."""
        self._port_change("reappear")
        return self._pty.path

    def _port_change(self, what: str) -> None:
        done = threading.Event()
        self._port_request = (what, done)
        if self._thread is None:
            self._apply_port_request()
        elif not done.wait(2.0):
            raise RuntimeError(f"emulator thread did not {what} its port")

    def _apply_port_request(self) -> None:
        """Called by the emulator's thread between two reads / writes."""
        request, self._port_request = self._port_request, None
        if request is None:
            return
        what, done = request
        self._pty.close()
        if what == "reappear":
            self._pty = PtyPair()
        done.set()

    # -- lifecycle --

    def start(self) -> Self:
        if self._thread is None:
            self._stop.clear()
            self._thread = threading.Thread(target=self._run, name=self.thread_name, daemon=True)
            self._thread.start()
        return self

    def close(self) -> None:
        self._stop.set()
        self._wake()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
        self._pty.close()

    def __enter__(self) -> Self:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _wake(self) -> None:
        """Wake the thread from a wait of its own (close() calls it after setting the stop)."""

    def _run(self) -> None:
        raise NotImplementedError
