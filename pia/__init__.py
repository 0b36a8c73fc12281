"""pia: reference implementation of PIA-MBRL (physics-informed data augmentation for
model-based RL), with a NumPy vehicle ODE, a target simulator, tracks, a gymnasium racing
environment, a flat-file transition store and compact JAX agents."""

import os
import re
from importlib import metadata

__version__ = "0.1.0"

SUPPORTED = {
    "numpy": ("1.26", "2.5"),
    "gymnasium": ("1.1", "1.5"),
    "jax": ("0.5", "0.11"),
    "optax": ("0.2.5", "0.3"),
}
"""package: (lowest supported, first unsupported) release: the core ranges of pyproject.toml,
both ends tested (README, Install); extras check theirs where they are imported."""

SKIP_CHECK_ENV = "PIA_SKIP_VERSION_CHECK"


class UnsupportedVersionError(ImportError):
    """An installed dependency is outside the range pia is tested with."""


def _release(version: str, width: int = 6) -> tuple[int, ...]:
    """The numeric release of a version string, zero-padded to `width` parts so that tuples
    compare as versions: "2.0.0rc1" -> (2, 0, 0, 0, 0, 0), "0.4.30" -> (0, 4, 30, 0, 0, 0)."""
    match = re.match(r"\d+(?:\.\d+)*", version)
    if match is None:
        raise UnsupportedVersionError(f"cannot read the version string {version!r}")
    parts = tuple(int(part) for part in match.group().split("."))
    return parts + (0,) * (width - len(parts))


def check_version(
    package: str, lowest: str, first_unsupported: str, found: str | None = None
) -> None:
    """Raise UnsupportedVersionError naming `package`, the version found and the range unless
    lowest <= found < first_unsupported (pre-releases count as their release). `found`
    defaults to the installed distribution's version; a package not installed is not checked
    (its import fails with its own error). Skipped when $PIA_SKIP_VERSION_CHECK is set."""
    if os.environ.get(SKIP_CHECK_ENV):
        return
    if found is None:
        try:
            found = metadata.version(package)
        except metadata.PackageNotFoundError:
            return
    if not _release(lowest) <= _release(found) < _release(first_unsupported):
        spec = f"{package}>={lowest},<{first_unsupported}"
        raise UnsupportedVersionError(
            f"pia {__version__} supports {spec}, found {package} {found}: "
            f"pip install '{spec}' (or set {SKIP_CHECK_ENV}=1 to try this version anyway)"
        )


for _package, (_lowest, _first_unsupported) in SUPPORTED.items():
    check_version(_package, _lowest, _first_unsupported)

import gymnasium  # noqa: E402  (after the version check: an old gymnasium fails clearly)

if "pia/Racing-v0" not in gymnasium.registry:
    gymnasium.register(
        id="pia/Racing-v0",
        entry_point="pia.env.racing:RacingEnv",
        vector_entry_point="pia.env.vector:RacingVectorEnv",
    )
