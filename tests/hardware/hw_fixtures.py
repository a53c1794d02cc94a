"""Shared test helpers for tests/hardware (a uniquely named module, imported by the tests and
conftest alike): pymodbus's RTU server as a Modbus peer that is not ours, and driver configs."""

from __future__ import annotations

import asyncio
import logging
import threading
import time
from typing import Any

from agpt.hardware.eg2 import EG2Config
from agpt.hardware.emulated.faults import FaultInjector
from agpt.hardware.emulated.pty import PtyBridge
from agpt.hardware.profiles import ModbusGripperProfile

#: Generous per-attempt timeout for the tests that expect success: the 2-core CI box is shared,
#: and a thread can wait tens of milliseconds for a core.
OK_CONFIG = EG2Config(attempt_timeout_s=0.25, retries=2, call_budget_s=1.0, connect_budget_s=2.0)

#: Scheduling slack allowed on top of a time budget on a loaded 2-core box. The retry logic is
#: proven by the attempt counters; the wall-time checks catch a hang or an unbounded retry loop
#: (0.05 s flaked under the full suite).
SLACK_S = 0.25


class PymodbusPeer:
    """pymodbus's ModbusSerialServer on the device end of a PtyBridge, with the EG2 map.

    The datastore holds the profile's registers and nothing else, so any other address gets
    pymodbus's own "illegal data address" exception. ``accesses`` records (function code, address)
    of every register touched, through the SimDevice action hook.
    """

    def __init__(self, profile: ModbusGripperProfile, injector: FaultInjector, state: list[int]):
        from pymodbus.server import ModbusSerialServer
        from pymodbus.simulator import SimData, SimDevice
        from pymodbus.simulator.simutils import DataType

        logging.getLogger("pymodbus").setLevel(logging.ERROR)  # it warns on every CRC error
        self.profile = profile
        self.accesses: set[tuple[int, int]] = set()
        self.writes: list[tuple[int, int, list[int]]] = []
        self.bridge = PtyBridge(injector)

        async def action(
            function_code: int,
            start_address: int,
            address: int,
            count: int,
            current_registers: list[int],
            set_values: Any,
        ) -> None:
            for a in range(address, address + count):
                self.accesses.add((function_code, a))
            if set_values is not None:
                self.writes.append((function_code, address, list(set_values)))

        p = profile
        device = SimDevice(
            p.default_slave_id,
            simdata=[
                SimData(p.stop_register, values=0, datatype=DataType.REGISTERS),
                SimData(p.clear_error_register, values=0, datatype=DataType.REGISTERS),
                SimData(
                    p.setpoint_start, values=[0] * p.setpoint_count, datatype=DataType.REGISTERS
                ),
                SimData(p.state_start, values=state, datatype=DataType.REGISTERS),
            ],
            action=action,
        )
        self.loop = asyncio.new_event_loop()
        self._server: Any = None
        started = threading.Event()

        async def serve() -> None:
            self._server = ModbusSerialServer(
                device, port=self.bridge.device_path, baudrate=p.baudrate
            )
            started.set()
            await self._server.serve_forever()

        self._thread = threading.Thread(
            target=lambda: self.loop.run_until_complete(serve()), name="pymodbus-peer", daemon=True
        )
        self._thread.start()
        assert started.wait(5.0)
        time.sleep(0.2)  # let the server open the port

    @property
    def path(self) -> str:
        return self.bridge.host_path

    def close(self) -> None:
        if self._server is not None:
            fut = asyncio.run_coroutine_threadsafe(self._server.shutdown(), self.loop)
            fut.result(timeout=5.0)
        self._thread.join(timeout=5.0)
        self.loop.close()
        self.bridge.close()


#: State block the pymodbus peer serves: force 250, opening 480, current 300 mA, temperature -5 °C
#: (two's complement), no fault, status 6 (stopped on an object).
PEER_STATE = [250, 480, 300, 0x10000 - 5, 0, 6]
