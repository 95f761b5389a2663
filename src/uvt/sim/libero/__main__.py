"""``python -m uvt.sim.libero --check``: set LIBERO and LIBERO-PRO up offline and say where everything is."""

import sys

from uvt.sim.libero.assets import LiberoSetupError, main
from uvt.sim.libero.pro import ensure_liberopro


def check_liberopro() -> int:
    try:
        p = ensure_liberopro()
    except LiberoSetupError as e:
        print(f"LIBERO-PRO is not usable: {e}", file=sys.stderr)
        return 1
    print(f"LIBERO-PRO ok: package {p.package_dir}, config {p.config_file}")
    return 0


raise SystemExit(main() or check_liberopro())
