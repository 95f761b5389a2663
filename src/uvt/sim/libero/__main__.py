"""``python -m uvt.sim.libero --check``: set LIBERO up offline and say where everything is."""

from uvt.sim.libero.assets import main

raise SystemExit(main())
