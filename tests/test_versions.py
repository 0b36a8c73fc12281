"""Supported dependency ranges: pyproject.toml and pia.SUPPORTED agree, and an installed
version outside them stops `import pia` with the package, the version found and the range."""

from __future__ import annotations

import os
import re
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

import pia

ROOT = Path(__file__).resolve().parents[1]


def pyproject_ranges(requirements: list[str]) -> dict[str, tuple[str, str]]:
    """{name: (lower, upper)} of requirements written `name[extras]>=lower,<upper`."""
    out = {}
    for req in requirements:
        m = re.fullmatch(r"([A-Za-z0-9_.-]+)(?:\[[^]]*\])?>=([0-9.]+),<([0-9.]+)", req)
        assert m, f"pyproject.toml: {req!r} lacks a lower or an upper bound"
        out[m.group(1)] = (m.group(2), m.group(3))
    return out


@pytest.fixture(scope="module")
def project() -> dict:
    return tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]


def test_pyproject_core_ranges_are_the_checked_ones(project):
    assert pyproject_ranges(project["dependencies"]) == pia.SUPPORTED


def test_every_extra_has_both_bounds(project):
    for name, reqs in project["optional-dependencies"].items():
        ranges = pyproject_ranges([r for r in reqs if not r.startswith(("pytest", "hypothesis"))])
        assert ranges, f"extra {name!r} is empty"


def test_minari_extra_range_is_the_checked_one(project):
    from pia.interop.minari import MINARI_SUPPORTED

    assert pyproject_ranges(project["optional-dependencies"]["minari"])["minari"] == (
        MINARI_SUPPORTED
    )


@pytest.mark.parametrize("found", ["1.1.0", "1.1", "1.4.0", "1.4.99", "1.1.0rc1"])
def test_versions_inside_the_range_pass(found, monkeypatch):
    monkeypatch.delenv(pia.SKIP_CHECK_ENV, raising=False)
    pia.check_version("gymnasium", "1.1", "1.5", found=found)


@pytest.mark.parametrize("found", ["1.0.0", "0.29.1", "1.5.0", "1.5.0rc1", "2.0", "1.10.0"])
def test_versions_outside_the_range_raise_naming_package_version_and_range(found, monkeypatch):
    monkeypatch.delenv(pia.SKIP_CHECK_ENV, raising=False)
    with pytest.raises(pia.UnsupportedVersionError) as err:
        pia.check_version("gymnasium", "1.1", "1.5", found=found)
    msg = str(err.value)
    assert f"found gymnasium {found}" in msg and "gymnasium>=1.1,<1.5" in msg
    assert isinstance(err.value, ImportError)


def test_skip_variable_disables_the_check(monkeypatch):
    monkeypatch.setenv(pia.SKIP_CHECK_ENV, "1")
    pia.check_version("gymnasium", "1.1", "1.5", found="0.1")


def test_import_fails_with_an_installed_unsupported_version(tmp_path):
    """A gymnasium 1.0.0 distribution found first on sys.path (its metadata only: the module
    itself stays the installed one) makes `import pia` fail, before anything else runs."""
    dist = tmp_path / "gymnasium-1.0.0.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: gymnasium\nVersion: 1.0.0\n")
    env = {**os.environ, "PYTHONPATH": f"{tmp_path}{os.pathsep}{ROOT}"}
    env.pop(pia.SKIP_CHECK_ENV, None)
    cmd = [sys.executable, "-c", "import pia"]
    out = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=120)
    assert out.returncode != 0
    assert "UnsupportedVersionError" in out.stderr
    assert "found gymnasium 1.0.0" in out.stderr and "gymnasium>=1.1,<1.5" in out.stderr
    env[pia.SKIP_CHECK_ENV] = "1"
    out = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr[-2000:]


def test_float64_scope_works_on_this_jax_and_is_restored():
    """pia.jax_x64.x64 on every supported JAX (0.5 has no jax.enable_x64): float64 inside,
    the agents' float32 outside again."""
    import jax.numpy as jnp

    from pia.jax_x64 import x64

    with x64():
        assert jnp.asarray(1.0).dtype == jnp.float64
    assert jnp.asarray(1.0).dtype == jnp.float32
