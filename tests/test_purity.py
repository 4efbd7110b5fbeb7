"""The numerical core imports no viser and no serial (ARCHITECTURE: the core is pure)."""

import subprocess
import sys

CORE = ["params", "sma", "plant", "linearize", "estimator", "control", "closedloop",
        "reference", "metrics", "experiments"]  # fmt: skip


def test_core_imports_neither_viser_nor_serial():
    code = (
        "import sys\n"
        + "".join(f"import smaweb.engine.{m}\n" for m in CORE)
        + "bad = [m for m in sys.modules if m.split('.')[0] in ('viser', 'serial')]\n"
        "print(','.join(bad))\n"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == ""  # no viser.*, no serial.* module was imported
