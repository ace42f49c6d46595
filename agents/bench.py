"""``python -m agents.bench``: training-speed benchmark, :mod:`agents.benchmarks.bench`."""

import runpy

if __name__ == "__main__":
    runpy.run_module("agents.benchmarks.bench", run_name="__main__", alter_sys=True)
