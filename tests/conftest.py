"""What many test modules share: the forestcl command run as a user runs it, one Renderer for
the whole run, a script of scripts/ as a module, and a preset's growth traits."""

import importlib.util
import os
import subprocess
import sys

from pathlib import Path

import pytest

from forestcl.model.tree import TreeTraits

SCRIPTS = Path(__file__).resolve().parent.parent / "scripts"


def forestcl(*args, cwd=None, env=None, timeout=300) -> subprocess.CompletedProcess:
    """`python -m forestcl ARGS` in a subprocess; `env` adds to this process's environment."""
    return subprocess.run([sys.executable, "-m", "forestcl", *args], capture_output=True, text=True,
                          cwd=cwd, timeout=timeout, env=None if env is None else {**os.environ, **env})


def script(name: str):
    """scripts/NAME.py imported as a module (what a test shares with a measuring script), with
    its folder on the path as when it is run, for the scripts beside it that it imports."""
    if str(SCRIPTS) not in sys.path:
        sys.path.append(str(SCRIPTS))
    spec = importlib.util.spec_from_file_location(name, SCRIPTS / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="session")
def renderer():
    """One Renderer on the default device for every test that needs no settings of its own: its
    program builds once per test run."""
    from forestcl import Renderer
    return Renderer()


def traits_for(params, keys) -> TreeTraits:
    """The unjittered growth traits of `params` for trees with the given keys."""
    return TreeTraits(keys, params.ratio, params.spread, params.split_size, params.split_decay,
                      params.directedness, params.local_depth, params.tropism,
                      params.apical_dominance, params.phyllotaxis, params.whorl_size)
