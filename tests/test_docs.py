import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_api_reference_is_up_to_date():
    out = subprocess.run(
        [sys.executable, str(ROOT / "docs" / "gen_api.py"), "--check"],
        capture_output=True,
        text=True,
    )
    assert out.returncode == 0, out.stderr


def test_readme_has_exactly_the_two_commands_ci_runs():
    readme = (ROOT / "README.md").read_text()
    blocks = readme.split("```bash")[1:]
    commands = [
        line.strip()
        for block in blocks
        for line in block.split("```")[0].splitlines()
        if line.strip() and not line.strip().startswith("#")
    ]
    assert len(commands) == 2
    ci = (ROOT / ".ci" / "run").read_text()
    for command in commands:
        assert command in ci
