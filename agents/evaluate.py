"""``python -m agents.evaluate``: QA evaluation of a trained agent, :mod:`agents.probing.evaluate`."""

import runpy

if __name__ == "__main__":
    runpy.run_module("agents.probing.evaluate", run_name="__main__", alter_sys=True)
