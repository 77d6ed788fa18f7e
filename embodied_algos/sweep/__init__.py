"""Sweeps: a grid of ``embodied train`` + ``embodied eval`` cells run on Ray, and their reports.

* :mod:`~embodied_algos.sweep.config` — the ``experiments/<name>.yml`` format, checked key by key,
  expanded into a deterministic list of :class:`Cell` with stable ids.
* :mod:`~embodied_algos.sweep.cell` — one cell through the ``embodied`` command's own code path.
* :mod:`~embodied_algos.sweep.runner` — every cell on Ray (local or a cluster), resumable.
* :mod:`~embodied_algos.sweep.remote` — a cell on another node of a cluster: run in a scratch
  folder there, its folder (and checkpoints while it trains) sent back to the driver through Ray.
* :mod:`~embodied_algos.sweep.report` — markdown tables (mean ± 95 % CI over seeds) and PNG plots.

``embodied sweep --conf-file experiments/<name>.yml`` and ``embodied report results/<name>`` are the
command-line faces of :func:`run_sweep` and :func:`write_report` (docs/sweeps.md).
"""

from embodied_algos.sweep.config import Cell, SweepConfig, SweepConfigError, expand, load_sweep

__all__ = ["Cell", "SweepConfig", "SweepConfigError", "expand", "load_sweep", "run_sweep", "write_report"]


def __getattr__(name: str):  # the runner imports ray and the report matplotlib: load them on use
    if name == "run_sweep":
        from embodied_algos.sweep.runner import run_sweep

        return run_sweep
    if name == "write_report":
        from embodied_algos.sweep.report import write_report

        return write_report
    raise AttributeError(name)
