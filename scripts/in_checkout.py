"""A measuring script run again with another checkout's package first on the path, for a
side-by-side table: what its hidden `--json` flag prints there."""

from __future__ import annotations

import json
import os
import subprocess
import sys


def json_from(checkout: str, script: str, argv: list[str]):
    """What `python SCRIPT --json ARGV` prints last, as JSON, with `checkout` on PYTHONPATH."""
    env = dict(os.environ, PYTHONPATH=os.path.abspath(checkout))
    out = subprocess.run([sys.executable, script, "--json", *argv], env=env, check=True,
                         capture_output=True, text=True).stdout
    return json.loads(out.strip().splitlines()[-1])
