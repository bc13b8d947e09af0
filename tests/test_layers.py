"""The import contracts of setup.cfg hold (checked by import-linter, which reads every import,
function-local ones included): the layering complete > viz > reconstruct > semantics; torch only in
complete; the network, data and training packages without Open3D or pyrender; inside complete, the
commands over a batch and one scan's run, over the pipeline, over training, evaluation, data
generation, the network, the meshing of a completion and its configuration (so evaluation never
imports the pipeline, and nothing imports a command); no command imports another; inside viz,
sc-render on top."""
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from tests.conftest import REPO


def test_import_contracts_are_kept():
    linter = shutil.which("lint-imports", path=str(Path(sys.executable).parent)) or shutil.which("lint-imports")
    if linter is None:
        pytest.fail("lint-imports is not installed: pip install -e '.[test]' (it brings import-linter)")
    # From the repository root, import-linter reads the contracts from setup.cfg.
    run = subprocess.run([linter, "--no-cache"], cwd=REPO, capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, f"lint-imports exited {run.returncode}:\n{run.stdout}{run.stderr}"
    assert "0 broken" in run.stdout, run.stdout
    for contract in ("complete: cli > batch > run > pipeline > adapt > training > evaluation > synth | selfsup > network "
                     "> meshing > config > data | restraint > types",
                     "the network, data and training packages import neither Open3D nor pyrender",
                     "nothing imports a command-line entry point", "the commands are independent of each other"):
        assert contract in " ".join(run.stdout.split()), f"contract {contract!r} was not checked:\n{run.stdout}"
