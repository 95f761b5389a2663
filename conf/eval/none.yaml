# No rollout evaluation (the callback is not added).
enabled: false
