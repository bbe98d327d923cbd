"""The benchmarks: scripts run from the repository root as ``python -m benchmarks.NAME``
(``--help`` lists each one's options). They measure; the library does not import them.

- ``acrobot_lookahead``: how far an ``Acrobot-v1`` policy is from one exact improvement step.
- ``acrobot_recipe``: which parts of the acrobot's recipe matter (dominance × acceptance).
- ``agent_speed``: a ``gym.agent`` call against an ``env.step``; evaluation one by one, batched.
- ``behaviour_fingerprint``: what fits do, to check that a refactoring changes no behaviour.
- ``continuous_control``: the Box-action ids' settings, tuning and held-out seeds.
- ``critic``: the rollouts' critic against the library's defaults, judged in gymnasium.
- ``dqn_checkpoints``: DQN's final model against its best checkpoint.
- ``dqn_mountain_car``: transitions to a successful mountain-car policy, DRCPI against DQN.
- ``fit_speed``: full fits of this tree against an older revision, with the time per phase
  from the library's profiler labels.
- ``gpu_check``: the library on a CUDA machine, in one command.
- ``gym_tasks``: gymnasium's tasks by gymnasium's yardstick, torchdrcpi against DQN.
- ``lookahead_gym``: the fitted policies with and without a lookahead planner, in gymnasium.
- ``robustness``: success with and without noise over many seeds.
- ``robustness_gym``: the same policies in gymnasium's environments.
- ``rollout_efficiency``: fixed against adaptive rollout allocation, CRN, recovery attempts.
- ``rollouts``: rollout throughput with the SVM policy in the loop; full run times.
- ``simulators``: env-steps per second of the batched simulators.
- ``svm``: fit and decision-function speed against libsvm.
- ``table``: wall time per run of a sweep, with worker processes or Ray.

``_common`` holds what they share (seeds, timing, the JSONL records, the platform stamp);
records go under ``benchmarks/records/`` (its ``MANIFEST.md`` says what each one holds).
"""
