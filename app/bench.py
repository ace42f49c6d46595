"""``python -m app.bench``: the web app's benchmark, :mod:`lab.benchmarks.server` (kept as the everyday name)."""

import runpy

if __name__ == "__main__":
    runpy.run_module("lab.benchmarks.server", run_name="__main__", alter_sys=True)
