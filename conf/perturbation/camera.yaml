# Camera viewpoint shift (LIBERO-Plus "camera"). At strength 1: +-max_shift m per axis,
# a rotation of up to max_angle rad, fovy +-max_fovy deg. cameras: null = every rendered camera
# fixed in the world (not the eye-in-hand ones); or a list of names.
_target_: uvt.sim.perturb.CameraPose
strength: 0.5
cameras: null
max_shift: 0.10
max_angle: 0.26
max_fovy: 8.0
