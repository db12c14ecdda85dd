"""Experiments: sweeps of trials (``sweep.py``) and the commands built on them.

Every experiment command (``etgl coverage``, later ``ablate`` and ``compare``) lives in its own
module here and turns its flags into a list of ``TrialSpec``s; ``run_sweep`` writes the plan,
runs the trials on a local process pool or on Ray, and returns their outcomes. The shared
flags (``--workers``, ``--executor``, ``--out``...) are in ``options.py``. Importing this
package is cheap (no torch, no Ray): ``etgl --help`` must stay fast.
"""
