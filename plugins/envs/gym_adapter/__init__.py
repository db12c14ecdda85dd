"""Any installed Gymnasium goal env as an etgl environment: ``--env gym:ID``.

``GymGoalEnv`` makes ``gymnasium.make(ID, **kwargs)`` (importing Gymnasium-Robotics first when
the id is not registered yet, since that package registers its envs on import) and adapts it to
what etgl asks of an environment (spec/environments.md section 5):

- Checks, as one-paragraph ``UserError`` s (exit 2): the id is registered (with a near match
  and the ``robotics`` extra suggested), observations are a ``Dict`` holding ``observation``,
  ``achieved_goal`` and ``desired_goal``, the action space is a ``Box``, and there is a time
  limit (the made env's ``spec.max_episode_steps`` or the ``max_episode_steps`` setting).
- ``step``/``reset`` pass through; ``info["is_success"]`` is copied from ``success_key``
  (falling back to ``"success"``, which Gymnasium-Robotics' mazes use), so the loop counts
  successes of continuing tasks, which never terminate.
- ``end_at_success`` (the Fetch presets set it): an episode ends at its first success, as the
  thesis's loop and etgl's own envs end it; ``compute_terminated`` is then the env's own
  ``_is_success``. Gymnasium-Robotics' robot envs never terminate otherwise.
- ``compute_reward``/``compute_terminated`` broadcast over leading dimensions. The inner env's
  functions are called directly when they do; Gymnasium-Robotics' maze ``compute_terminated``
  (``bool(norm(a - d) <= 0.45)``) does not, so once, at construction, both are probed on
  ``[2, 3, g]`` and ``[6, g]`` batches against a row-by-row loop, and a function that fails,
  returns the wrong shape or other values is replaced by a known broadcasting rewrite of it
  (``KNOWN_VECTORISED``: the maze's ``compute_terminated``), if that passes the same probe, or
  else called row by row from then on (slower, right).
- Model access (``get_state``, ``set_state``, ``simulate``) where the env runs MuJoCo: the
  unwrapped env (or an env held in one of its attributes, such as the mazes' ``point_env``)
  exposes ``model``/``data`` and a ``frame_skip``. The state is MuJoCo's
  ``mjSTATE_INTEGRATION`` (it includes the solver's warm start, so replays are exact).
  ``simulate`` steps a separate scratch ``MjData`` the way ``MujocoEnv.step`` does: set the
  state, Gymnasium-Robotics ``PointEnv``'s velocity clip to [-5, 5] (+ ``mj_forward``) where
  the physics env has it, ``ctrl`` = the action clipped to the action box, ``mj_step``
  ``frame_skip`` times, ``mj_rnePostConstraint``. Achieved goals are ``qpos[goal_from_qpos]``;
  the indices are found at construction when, after a reset, ``achieved_goal`` equals
  ``qpos[:goal_dim]``. Construction then replays a few random actions both in the real env
  and in ``simulate`` and offers model access only if the states agree exactly; otherwise
  (no MuJoCo, a step this recipe does not reproduce, goals not in ``qpos``) the adapter has no
  ``get_state``/``set_state``/``simulate`` at all, so ``isinstance(env, ModelAccess)`` is
  False and strategies that need a model stop with exit 2. ``model_access_note`` says which.
  The state is the physics only: a goal the env keeps in Python (the mazes' ``goal``) is not
  part of it, and ``set_state`` does not move it.

The probe resets the inner env once, unseeded, at construction (before any ``reset`` of the
caller's); ``np_random`` is the inner env's generator, so checkpoints save the stream that
actually drives the env. ``reversible`` is False: nothing is known about walking moves back.
The adapter is a ``gymnasium.Env``, not a ``Wrapper``: ``unwrapped`` is the adapter, and
capabilities are judged on it.

- ``config.py``: the adapter's settings;
- ``making.py``: ``gymnasium.make`` of the id, and the paragraph when that fails;
- ``goals.py``: the inner env's goal functions, made to broadcast;
- ``mujoco_model.py``: model access for a MuJoCo env (``MujocoEnv``, the mazes' physics env);
- ``robot_model.py``: model access for a Gymnasium-Robotics robot env (Fetch, the hand);
- ``env.py``: ``GymGoalEnv`` and the classes with model access it turns into.
"""
