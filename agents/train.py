"""``python -m agents.train``: the training driver, :mod:`agents.training.train`."""

import runpy

if __name__ == "__main__":
    runpy.run_module("agents.training.train", run_name="__main__", alter_sys=True)
