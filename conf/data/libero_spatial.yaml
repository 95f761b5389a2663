# LIBERO-Spatial (docs/libero.md): LIBERO's scenes and BDDL tasks on robosuite 1.5. Collection runs our
# scripted experts from freshly sampled scenes (never the benchmark's evaluation init states) and the
# evaluation runs LIBERO's protocol (uvt.sim.tasks_libero). The other LIBERO suites inherit this file.
# Your own LIBERO files instead: data.demos_dir=/data/libero_spatial data.key_map=libero data.image_size=128
suite: libero_spatial
format: hdf5                # hdf5 (robomimic layout) | lerobot (a LeRobot v3 dataset as demos_dir)
demos_dir: null             # your own demos (LIBERO's released HDF5 files with key_map=libero): replaces collection
tasks: null                 # null = every task of the suite; or a list of LIBERO task names
demos_per_task: 20          # successful expert demos per task (LIBERO releases 50 human demos)
image_size: 64              # H = W of the recorded frames (LIBERO's files: 128)
cameras: [agentview, robot0_eye_in_hand]   # batch view order
chunk: 8                    # k: action chunk a_{t:t+k}
frame_gap: 8                # future frame t+gap (LAM input)
seed: 0
workers: null               # collection processes; null = one per CPU core
train_fraction: 0.9
batch_size: 32
num_workers: 0
key_map: null               # null = robomimic names (our demos); libero for LIBERO's own files
feature_map: null
render: replay              # experts step physics-only; frames rendered from the saved states afterwards, in parallel
render_mode: standard       # standard | lite: decimated visual meshes, 2.5-4x faster CPU rendering (docs/libero.md)
