"""How ``checkpoints_before_flat_stacks.pt`` was made: with the update before flat stacks
(per-network ``torch.optim.Adam(fused=True)``, autograd; main at ff87e79), from the repository
root, ``PYTHONPATH=.:tests python tests/data/checkpoints_before_flat_stacks.py OUT.pt``.
For DDPG, TD3 and SAC: the algorithm's state after 5 updates (PER weights, avg-n windows in
every other batch), the statistics of the 3 updates after it, and the state after those.
``tests/test_checkpoint.py`` loads it into today's update."""

import copy
import sys

import numpy as np
import torch
from test_population import member_ctx, random_targets

from etgl_cli.algorithms.ddpg import DDPG, DDPGConfig
from etgl_cli.algorithms.sac import SAC, SACConfig
from etgl_cli.algorithms.td3 import TD3, TD3Config

torch.set_num_threads(1)
CASES = {
    "ddpg": (DDPG, DDPGConfig(hidden=[8, 8], preact_l2=1e-3)),
    "td3": (TD3, TD3Config(hidden=[8, 8], policy_delay=2)),
    "sac": (SAC, SACConfig(hidden=[8, 8])),
}
out = {}
for name, (cls, cfg) in CASES.items():
    algo = cls(cfg, member_ctx(7))
    rng = np.random.default_rng(11)
    for i in range(5):
        algo.update(random_targets(rng, 16, 3 if i % 2 else None, per=True))
    state = copy.deepcopy(algo.state_dict())  # a state_dict holds live tensors
    stats = []
    for i in range(3):
        s = algo.update(random_targets(rng, 16, 3 if i % 2 else None, per=True))
        stats.append({k: torch.as_tensor(v).detach().clone() for k, v in s.items()})
    out[name] = {"checkpoint": state, "next_stats": stats, "after": algo.state_dict()}
torch.save(out, sys.argv[1])
