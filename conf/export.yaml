# Our demo files as a LeRobot dataset (v3.0), docs/data.md#lerobot:
#   python -m uvt.data.export format=lerobot demos_dir=<dir of *.hdf5> out_dir=<new dataset dir> repo_id=<user>/<name>
format: lerobot          # the only export format
demos_dir: null          # required: a directory of <Task>.hdf5 files (robomimic layout)
out_dir: null            # required: the new dataset's root; built in <out_dir>.part and renamed when complete
repo_id: null            # required: the LeRobot/hub dataset name, e.g. user/uvt_single_arm
key_map: null            # how to read the HDF5 files: null (robomimic names), libero, or a dict (docs/data.md)
tasks: null              # null = every file; or a list of task names
fps: 20                  # robosuite's control_freq; a file recorded at another control_freq is refused
use_videos: true         # false: frames as lossless PNG images inside the parquet files (larger)
vcodec: libsvtav1        # libsvtav1 (LeRobot's default, AV1) | h264 | hevc
overwrite: false         # replace an existing out_dir (the old one stays whole until the new one is)
