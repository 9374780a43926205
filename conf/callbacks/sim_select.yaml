# m's callbacks: the sim rollouts (sim_rollout.yaml) and the closed-loop choice of its checkpoint
# (ego_lightning.callbacks.sim_select): at every validation epoch the module's control drives seeded episodes of
# seeds no evaluation uses (900 on; the evaluations use 1000 on) and logs select/score, which the experiment
# monitors (optimized_metric: select/score, optimized_mode: max).
# _self_ first: sim_select comes before sim_rollout, so at the end of training it has written each control's best
# networks into the kept checkpoint before the final rollout reads it.
defaults:
  - _self_
  - sim_rollout

sim_select:
  _target_: ego_lightning.callbacks.sim_select.ClosedLoopSelection
  combinations:             # oracle perception only: m is chosen on its own, not on r
    - {perception: oracle, control: ours}
  tasks: [clear_table]      # the task m's trainings differ on; Oracle + Our control pushes 18-20 of 20 with each m measured
  episodes: ${scale.rollout.select_episodes}
  seed: 900
  settings: ${sim}
  jobs: 1                   # > 1: the combinations side by side in job processes of one thread each
  tie_weight: 0.1           # + this times the mean cleared fraction: of equal successes, the further wins
