# Serve a uvt checkpoint over openpi's websocket protocol (docs/serving.md):
#   python -m uvt.serve ckpt_path=PATH [port=8000] [host=127.0.0.1]
# Connect with openpi's client (openpi_client.websocket_client_policy.WebsocketClientPolicy) or
# evaluate it with `python eval.py policy=remote host=... port=...`.
defaults:
  - override hydra/job_logging: stdout     # console logging only: a server writes no run directory
  - _self_

ckpt_path: ???
host: 127.0.0.1            # loopback only. No auth in the protocol: expose via an SSH tunnel or a TLS+auth proxy
port: 8000                 # 0 = any free port (printed at start)
device: auto               # auto = cuda when available, else cpu
num_threads: null          # torch CPU threads (null: torch's default)
# Request keys (openpi's LIBERO example by default). One image key per camera, in the policy's
# view order; images arrive uint8 HWC at any size and are resized with pad to the policy's size.
cameras: [agentview, robot0_eye_in_hand]
keys:
  images: [observation/image, observation/wrist_image]
  state: observation/state
  prompt: prompt
default_prompt: null       # used when a request has no prompt key (null: the key is required)
instructions: null         # instruction strings to advertise in the metadata (the tasks it was trained on)
max_queue: 8               # requests waiting for the policy before new ones are refused (`busy:`)
max_batch: 32              # observations per batched request / per merged predict_action call
merge_requests: false      # stack queued requests of different clients into one call (throughput;
                           # a sampling policy's noise is then shared by the merged requests)
max_message_mb: 32         # larger frames close the connection (websocket code 1009)

hydra:
  output_subdir: null
  run:
    dir: .
  job:
    chdir: false
