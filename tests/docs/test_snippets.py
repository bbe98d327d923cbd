"""The README's and getting started's Python snippets type-check."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from tests.paths import ROOT


def _python_blocks(path: Path) -> str:
    text = path.read_text()
    return "\n".join(re.findall(r"```python\n(.*?)```", text, re.S))


@pytest.mark.slow  # 5-20 s
def test_readme_and_getting_started_snippets_type_check(tmp_path):
    pytest.importorskip("mypy", reason="mypy is in the dev extra")
    config = tmp_path / "mypy.ini"
    # the snippets are checked; the library is read (silently), torch and friends are not
    config.write_text(
        "[mypy]\nfollow_imports = silent\nignore_missing_imports = True\n"
        "[mypy-torch.*,numpy.*,scipy.*,matplotlib.*,pytorch_kinematics.*]\n"
        "follow_imports = skip\n"
    )
    files = []
    for page in (ROOT / "README.md", ROOT / "docs" / "getting_started.md"):
        code = _python_blocks(page)
        assert "torchdrcpi" in code, page
        f = tmp_path / f"snippet_{page.stem}.py"
        f.write_text(code)
        files.append(str(f))
    env = {**os.environ, "PYTHONPATH": str(ROOT), "MYPYPATH": str(ROOT)}
    proc = subprocess.run(
        [sys.executable, "-m", "mypy", "--config-file", str(config), "--no-incremental", *files],
        capture_output=True,
        text=True,
        env=env,
        cwd=tmp_path,
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
