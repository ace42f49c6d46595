"""``python -m agents.bench``: training-speed benchmark, :mod:`lab.benchmarks.training`."""

import runpy

if __name__ == "__main__":
    runpy.run_module("lab.benchmarks.training", run_name="__main__", alter_sys=True)
