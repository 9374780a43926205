# @package sim
# The closed-loop episode settings (ego_lightning.sim.evaluate.EpisodeSettings), shared by
# `python -m ego_lightning.rollout` (conf/rollout.yaml) and the training-time sim-rollout callback
# (conf/callbacks/sim_rollout.yaml): both include this one node, so every value is written once.
image_size: ${scale.image_size}   # robot-camera frames (W, H) for the perception and the videos
delta: ${oc.select:data.delta,30}   # Δ frames (1 s at 30 Hz): the logs' horizon when training on them
alpha: 0.1                  # low-pass of the commanded future pose per 30 Hz step (ego_lightning.sim.episode)
servo_gain: 0.0             # control ours|base: image-space integral correction (ego_lightning.sim.policies; 0: off)
# how ours|base turn m's output into the command: differential Z_t + m(Ŷ) - m(Y_t) (cancels m's bias at the current
# pose, which ours, fed its own pose back, turns into a drift) | direct m(Ŷ) (the paper); each the form it does best with
# (commanded: the difference around m's previous command, through forward kinematics: an option; ego_lightning.sim.policies)
control_form: {ours: differential, base: direct}
# differential|commanded: the share of m's pull back to the operator's postures the difference keeps, beta * (m(Z, Y, Y) - Z)
# (0: the pure difference, whose free joints, the gripper's height among them, wander; 1: direct; ego_lightning.sim.policies;
# 0.1 clears the table more often with the oracle on four trainings of m: docs/figures.md, "m's free joints")
control_pull: 0.1
perception_every: 1         # run the perception every n control steps (the paper: ~10 Hz, i.e. 3)
ik_plane_height: ${oc.select:model.ik_plane_height,0.06}   # control ik: metres above the table top of the 2-D target
frames: {push_trivet: 300, clear_table: 700}   # episode length (control steps at 30 Hz) per task
push_contact: line          # push_trivet's demonstrator: its rod meets the trivet on the line from the destination through
                            # its centre (line) | on its camera side whatever the way (below: world 2.2's hand; ego_lightning.sim.scene)
clear_plan: sequential      # clear_table's demonstrator: sequential (one arm after the other, nearest object first) | together
                            # (both arms at once, the plan of the labelled robot-camera frames) | clips (the interaction
                            # clips' sweep drawn on the robot's image: a perfect learner's path; ego_lightning.sim.scene)
future_threshold: null      # perception ours|no_motion|ssd_future: score a my_* box needs (null: the checkpoint's own)
demo_speed: 1.0             # the scripted demonstrator's pace (the oracle's path, the path error's reference): 1 is about
                            # half the interaction clips' pace; the labelled robot-camera frames always use 1
# perception ours|no_motion: the drawn gripper's box centre minus its palm (1280x720 px), a fixed calibration that
# turns a predicted box into a gripper target (nothing of the scene is read); `rollout diagnose=true` reports it
# ("Drawn gripper box centre minus palm"): these are its means over oracle + IK episodes of both tasks.
box_offset_px: {left: [18.0, -18.0], right: [-17.0, -21.0]}
# perception ours: its goal is the future box less that offset (box) | the gripper's own projection (forward kinematics
# and the camera calibration) plus move_gain x the predicted move, the future box's centre less the present one's
# (move: no calibration; pushes 10/40 against box's 9/40, and 7/40 at move_gain 1.4: docs/figures.md, "The goal as a move")
future_target: box
move_gain: 1.0
hold_future: false          # true: an arm with no prediction keeps its last one as the goal until the step it was made for
# how a prediction made at step s for s+Δ becomes the goal: ahead (at once: the command leads the predicted path) |
# on_time (it waits for its step, less `lead` steps for the low-pass's lag: the arm walks the path at the predicted pace)
follow: ahead
lead: 10
