"""pia.compile_cache: the command line's JAX persistent compilation cache, its folder and its
switches. Each case runs in a fresh interpreter (the cache is process-wide JAX config, and
this test process has its own, tests/conftest.py)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

PROBE = """
import json, os, sys
from pia import compile_cache
directory = compile_cache.enable()
import jax, jax.numpy as jnp
jax.jit(lambda x: jnp.sin(x) * 2.0)(jnp.arange(3.0)).block_until_ready()
print(json.dumps({"returned": directory, "env": os.environ["JAX_COMPILATION_CACHE_DIR"],
                  "jax": jax.config.jax_compilation_cache_dir}))
"""


def _probe(env_changes: dict, code: str = PROBE) -> dict:
    env = {k: v for k, v in os.environ.items() if not k.startswith(("JAX_", "PIA_JAX"))}
    env.update(env_changes)
    env["JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS"] = "0"  # cache even this tiny program
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=env, check=True,
                         capture_output=True, text=True)  # fmt: skip
    return {**json.loads(out.stdout.strip().splitlines()[-1]), "stderr": out.stderr}


def test_cache_folder_is_created_and_filled(tmp_path):
    folder = tmp_path / "cache" / "jax"
    out = _probe({"PIA_JAX_CACHE_DIR": str(folder)})
    assert out["returned"] == out["env"] == out["jax"] == str(folder)
    assert any(folder.iterdir())  # the compiled program was written


def test_default_folder_is_under_the_user_cache(tmp_path):
    out = _probe({"XDG_CACHE_HOME": str(tmp_path)})
    assert out["returned"] == str(tmp_path / "pia" / "jax")
    assert any((tmp_path / "pia" / "jax").iterdir())


def test_empty_setting_turns_it_off(tmp_path):
    out = _probe({"PIA_JAX_CACHE_DIR": "", "XDG_CACHE_HOME": str(tmp_path)})
    assert out["returned"] is None and out["env"] == "" and not out["jax"]
    assert not (tmp_path / "pia").exists()


def test_jax_own_setting_is_kept(tmp_path):
    mine = tmp_path / "mine"
    out = _probe({"JAX_COMPILATION_CACHE_DIR": str(mine), "PIA_JAX_CACHE_DIR": str(tmp_path)})
    assert out["returned"] == out["env"] == str(mine)


def test_unwritable_folder_turns_it_off_and_says_why(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    out = _probe({"PIA_JAX_CACHE_DIR": str(blocker / "jax")})
    assert out["returned"] is None and out["env"] == ""
    assert "compilation cache off" in out["stderr"] and "PIA_JAX_CACHE_DIR" in out["stderr"]


def test_the_command_line_turns_it_on(tmp_path):
    code = (
        "import json, os\nfrom pia.commands import main\n"
        "try:\n    main(['--help'])\nexcept SystemExit:\n    pass\n"
        "print(json.dumps({'returned': None, 'env': os.environ['JAX_COMPILATION_CACHE_DIR'],"
        " 'jax': None}))"
    )
    out = _probe({"PIA_JAX_CACHE_DIR": str(tmp_path / "c")}, code)
    assert out["env"] == str(tmp_path / "c") and (tmp_path / "c").is_dir()
