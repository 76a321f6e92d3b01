"""Commands import what they use: lazy package names (PEP 562) keep the start of a run short."""

import subprocess
import sys

from conftest import ROOT


def test_parsing_a_config_does_not_import_the_simulator(tmp_path):
    """Parsing a config with [[simulate]] scenarios needs only their spec: the simulator, the
    scheduled law and the lookup behind it are imported when a scenario is flown (lazy package
    names, PEP 562); every exported name still resolves."""
    code = ("import sys\nfrom schedgen.run import pipeline\n"
            f"pipeline.load_config({str(ROOT / 'configs' / 'f16.toml')!r})\n"
            "print(sorted(m for m in ('schedgen.analysis.simulate.core', 'schedgen.schedule.controller', "
            "'schedgen.schedule.lookup') if m in sys.modules))\n"
            "import schedgen.analysis.simulate as s\n"
            "print(all(getattr(s, n) is not None for n in s.__all__))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=tmp_path)
    assert out.stdout.split() == ["[]", "True"], out.stderr
