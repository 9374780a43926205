# The manipulation network m (paper §III-C): seven FC layers 32, 32, 32, 16, 16, 16, 7, one network per arm.
_target_: ego_lightning.modules.manipulation.ManipulationModule
_convert_: all
variants: [ours]          # ours: (Z_t, Y_t, Y_t+Δ) -> Z_t+Δ; base: 2-D hand location -> 7 joints (Table IV baseline)
target: offset            # offset: predict Z_t+Δ - Z_t (the authors' later code) | absolute: predict Z_t+Δ
hidden: [32, 32, 32, 16, 16, 16]
lr: 0.003
weight_decay: 0.0
reach_eval_samples: 1000  # test samples per arm scored by forward kinematics (reach error)
ik_reference: true        # also score PyBullet IK towards the target back-projected onto the plane below
ik_plane_height: 0.06     # metres above the table top (the demonstrator's gripper height in the simulator)
