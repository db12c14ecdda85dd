"""The run folder: the unit everything else reads (``--resume``, sweeps, reports). One module
per concept; each name is imported from the module it lives in:

- ``files``: which files make a folder a run's, creating one, atomic and durable writes;
- ``lock``: one writer per folder (``RunLock``, ``lock_holder``) and the refusal of a folder
  in use (``in_use``);
- ``status``: ``run.json`` (``RunStatus``, ``read_status``) and ``inspect_run``, what a folder
  holds, read once;
- ``checkpoints``: the last two checkpoints, verified by checksum, and ``best.pt``;
- ``run_config``: the config a folder was started with, and the refusal of an edit since;
- ``folder``: ``RunFolder``, everything a trial writes into its folder.
"""
