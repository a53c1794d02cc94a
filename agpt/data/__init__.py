"""agpt.data: the run-log recorder, reader and replay, and the paper's datasets.

* :mod:`agpt.data.schema` -- the log columns (:class:`Column`, :func:`make_schema`).
* :mod:`agpt.data.recorder` -- :class:`RunRecorder`, the one writer for every run.
* :mod:`agpt.data.reader` -- :func:`read_log`, with schema-version and column checks.
* :mod:`agpt.data.replay` -- :class:`ReplayBackend`, a log served through the device interfaces.
* :mod:`agpt.data.dataset` -- a built dataset: its three sets, loading one checked (building
  one is :mod:`agpt.demo.datasets`).

See docs/data.md. Nothing heavy is imported here (no MuJoCo): a controller on hardware records
through this package without the simulator installed.
"""

from agpt.data.reader import LogSchemaError, RunLog, read_log, read_meta
from agpt.data.recorder import RecorderError, RunRecorder, sim_row, tick_row
from agpt.data.schema import SCHEMA_VERSION, Column, Schema, make_schema

__all__ = [
    "SCHEMA_VERSION",
    "Column",
    "LogSchemaError",
    "RecorderError",
    "RunLog",
    "RunRecorder",
    "Schema",
    "make_schema",
    "read_log",
    "read_meta",
    "sim_row",
    "tick_row",
]
