"""rowbag: offline open-loop replay of GPS-free vineyard row navigation on field logs.

The Python API (what the commands themselves call; every argument pickles, so a call can run
in any worker — Ray, Dask, multiprocessing):

- ``replay_bag(path, outdir, config) -> Summary``: one bag's outputs into ``outdir``
  (complete or absent);
- ``evaluate_bag(path, row, config, zone=None, replay_dir=None) -> (run, row_line, series)``:
  the thesis metrics of one bag's GPS track (``row``: ``RowSpec``);
- ``replay_bags(inputs, outdir, config, settings=None) -> FleetResult``: many bags and
  directory trees, on the local pool or Ray, with ``runs.parquet``;
- ``find_bags(inputs)``, ``Config`` / ``load_config(path)``, ``RowSpec``, ``ExecutorSettings``.
"""

from __future__ import annotations

from typing import Any

__version__ = "0.1.0"

_API = {
    "replay_bag": "rowbag.replay",
    "Summary": "rowbag.replay",
    "evaluate_bag": "rowbag.evaluate",
    "RowSpec": "rowbag.evaluate",
    "Config": "rowbag.config",
    "load_config": "rowbag.config",
    "find_bags": "rowbag.fleet.discovery",
    "ExecutorSettings": "rowbag.fleet.executor",
    "FleetResult": "rowbag.fleet.run",
}
__all__ = ["__version__", "replay_bags", *_API]


def __getattr__(name: str) -> Any:  # imported on first use: ``import rowbag`` stays light for the CLI
    import importlib

    if name == "replay_bags":
        return importlib.import_module("rowbag.fleet.run").replay_fleet
    if name in _API:
        return getattr(importlib.import_module(_API[name]), name)
    raise AttributeError(f"module 'rowbag' has no attribute {name!r}")
