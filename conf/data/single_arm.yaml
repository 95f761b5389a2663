# Demo data of the single-arm suite: collection (uvt.sim) and training samples (uvt.data.DemoDataModule).
suite: single_arm
format: hdf5                # hdf5 (robomimic layout) | lerobot (a LeRobot v3 dataset as demos_dir)
demos_dir: null             # your own demos (a dir of HDF5 files, or a LeRobot dataset root): replaces collection (docs/data.md)
# The main job's tasks: the two the default policy learns within its budget (docs/results.md, "Default run").
# The benchmark (conf/benchmark/default.yaml, every sweep) trains on all five: tasks: null.
tasks: [Lift, Door]         # null = every task of the suite; or a list of task names
demos_per_task: 50          # successful demos collected per task
image_size: 64              # H = W of the recorded camera frames
cameras: [agentview, robot0_eye_in_hand]   # robosuite camera names; batch view order
chunk: 8                    # k: action chunk a_{t:t+k}
frame_gap: 8                # future frame t+gap (LAM input)
seed: 0
workers: null               # collection processes; null = one per CPU core
train_fraction: 0.9         # demos per file in /mask/train (the rest in /mask/valid)
batch_size: 32
num_workers: 0              # DataLoader workers (samples are in memory; 0 is fast on CPU)
key_map: null               # null = robomimic names; "libero" or a dict (see docs/data.md)
feature_map: null           # format=lerobot: null = observation.images.<camera>, observation.state, action; or a dict (docs/data.md#lerobot)
render_mode: standard       # standard | lite (LIBERO scenes only: decimated meshes, docs/libero.md)
