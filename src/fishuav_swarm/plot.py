"""``python -m fishuav_swarm.plot RUN_DIR``: the figures, GIF and report of a run directory.

The command stays here for users; the code is :mod:`fishuav_swarm.viz.plot`.
"""

from fishuav_swarm.viz.plot import main, plot_run

__all__ = ["main", "plot_run"]

if __name__ == "__main__":
    raise SystemExit(main())
