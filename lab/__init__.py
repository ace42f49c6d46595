"""The laboratory: diagnostics, benchmarks and each experiment's scripts, apart from the library.

The library (``agents``, ``env``, ``app``) never imports this package; the everyday commands that
live here keep their old names as thin ``runpy`` shims (``python -m agents.bench``, ``python -m app.bench``).

- :mod:`lab.diagnostics`: offline measurements of a network or a trained agent (perception, readouts,
  supervised QA without RL, SimCore's predictions, gradients, the probe's oracle check).
- :mod:`lab.benchmarks`: speed of the room, the training loop, the learner's phases and the web app.
- :mod:`lab.contact_sheet`: the 50 shapes drawn by the room's own renderer.
- ``lab/experiments/<name>/``: the programs behind ``docs/results/<name>/`` (which keeps only results).
"""
