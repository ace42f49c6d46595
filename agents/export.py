"""``python -m agents.export``: export a run for serving, :mod:`agents.training.export`."""

import runpy

if __name__ == "__main__":
    runpy.run_module("agents.training.export", run_name="__main__", alter_sys=True)
