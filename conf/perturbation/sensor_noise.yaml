# Camera sensor noise on the uint8 images (LIBERO-Plus "sensor noise").
# mode: gaussian | salt_pepper | both. At strength 1: sigma = max_sigma, fraction = max_fraction.
_target_: uvt.sim.perturb.SensorNoise
strength: 0.5
mode: gaussian
max_sigma: 40.0
max_fraction: 0.1
