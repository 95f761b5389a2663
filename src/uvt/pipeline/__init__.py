"""The pipeline: the stage graph and ``run(cfg)`` (``graph``), its types (``base``), the cached stage
builders (``stages``), the policy stage (``policy``), the artifact cache (``cache``), Trainer arguments,
launch checks and ranks (``trainer``), the policy's loggers (``loggers``) and the up-front checks
(``checks``). Import what you need from those modules: this package imports nothing on its own, so a
light module (``trainer``) stays light."""
