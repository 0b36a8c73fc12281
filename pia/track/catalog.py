"""Which tracks exist: the paper's codes and splits, TUMFTM stems, the built-in circuits.

Paper splits (Section 4 "Tasks", Appendix B.1): 1T = {BRN}, 3T = 1T + {MNZ, CHN},
6T = 3T + {MON, IML, LAS}, 9T = 6T + {SUK, TSU, RAM}, 12T = 9T + {ZAN, SPA, NED},
Test = {IND, RBR, SIL}. The text's 12T names Zandvoort twice (ZAN and NED) while B.1 lists
Bathurst (AUT) as the twelfth training track; we read ZAN as AUT so that 12T has twelve
distinct circuits (reference/tracks.md). Six circuits are missing from the TUMFTM database;
their substitutes are listed, with the reasons, in reference/tracks.md.
"""

from __future__ import annotations

from pia.track.procedural import LayoutConfig

PAPER_CODES: dict[str, str] = {
    "BRN": "Catalunya",
    "MNZ": "Monza",
    "CHN": "Shanghai",
    "CHI": "Shanghai",  # Appendix B.1 spelling
    "SUK": "Suzuka",
    "NED": "Zandvoort",
    "ZAN": "Zandvoort",
    "SPA": "Spa",
    "SIL": "Silverstone",
    "RBR": "Spielberg",
    "IND": "IMS",
    # Substitutes for circuits the database lacks (SOURCE.md, first choice).
    "MON": "Budapest",
    "IML": "SaoPaulo",
    "LAS": "BrandsHatch",
    "TSU": "Norisring",
    "RAM": "Spa",
    "AUT": "Sochi",
}
"""Paper code -> TUMFTM file stem (AUT uses the alternative Sochi, since RAM already uses Spa)."""

SUBSTITUTED = ("MON", "IML", "LAS", "TSU", "RAM", "AUT")
"""Codes whose circuit is not in the database and is replaced by a similar one."""

_TRAIN_ORDER = ["BRN", "MNZ", "CHN", "MON", "IML", "LAS", "SUK", "TSU", "RAM", "NED", "SPA", "AUT"]

SPLITS: dict[str, tuple[str, ...]] = {
    "1T": tuple(_TRAIN_ORDER[:1]),
    "3T": tuple(_TRAIN_ORDER[:3]),
    "6T": tuple(_TRAIN_ORDER[:6]),
    "9T": tuple(_TRAIN_ORDER[:9]),
    "12T": tuple(_TRAIN_ORDER[:12]),
    "Test": ("IND", "RBR", "SIL"),
}
"""The paper's nested training splits and the held-out test tracks, as paper codes."""

# Built-in procedural circuits: 15 training + 3 test, nested like the paper's splits.
# Each entry is data: the generator's parameters (the seed included) fix the layout.
BUILTIN_LAYOUTS: dict[str, LayoutConfig] = {
    "alder": LayoutConfig(seed=101, length_m=4600, corners=12, width_m=12.0),
    "birch": LayoutConfig(seed=102, length_m=5800, corners=11, width_m=11.0, clockwise=True),
    "cedar": LayoutConfig(seed=103, length_m=5400, corners=13, width_m=13.5, hairpins=3),
    "dogwood": LayoutConfig(seed=104, length_m=3300, corners=12, width_m=10.5, hairpins=3),
    "elm": LayoutConfig(seed=105, length_m=4900, corners=10, width_m=12.5, clockwise=True),
    "fir": LayoutConfig(seed=106, length_m=3900, corners=11, width_m=10.5, dents=3),
    "ginkgo": LayoutConfig(seed=107, length_m=5800, corners=12, width_m=11.0),
    "hazel": LayoutConfig(seed=108, length_m=2300, corners=8, width_m=14.0, hairpins=2),
    "ironwood": LayoutConfig(seed=109, length_m=5900, corners=9, width_m=13.0, clockwise=True),
    "juniper": LayoutConfig(seed=110, length_m=4300, corners=12, width_m=11.5, clockwise=True),
    "kapok": LayoutConfig(seed=111, length_m=5000, corners=14, width_m=11.0, dents=3),
    "larch": LayoutConfig(seed=112, length_m=4200, corners=10, width_m=15.0, clockwise=True),
    "maple": LayoutConfig(seed=113, length_m=3600, corners=10, width_m=12.0, hairpins=1),
    "nutmeg": LayoutConfig(seed=114, length_m=4500, corners=11, width_m=13.0, clockwise=True),
    "olive": LayoutConfig(seed=115, length_m=5200, corners=12, width_m=14.0, hairpins=3),
    "redwood": LayoutConfig(seed=116, length_m=4300, corners=11, width_m=11.0, clockwise=True),
    "sequoia": LayoutConfig(seed=117, length_m=5700, corners=13, width_m=13.0),
}
"""Procedural built-in circuits by name (generator parameters; see procedural.py)."""

OVAL_NAME = "oval"
"""The built-in oval (Indianapolis-like rounded rectangle, anticlockwise, 15.3 m wide)."""

_BUILTIN_TRAIN = [
    "alder",
    "birch",
    "cedar",
    "dogwood",
    "elm",
    "fir",
    "ginkgo",
    "hazel",
    "ironwood",
    "juniper",
    "kapok",
    "larch",
    "maple",
    "nutmeg",
    "olive",
]

BUILTIN_SPLITS: dict[str, tuple[str, ...]] = {
    "1T": tuple(_BUILTIN_TRAIN[:1]),
    "3T": tuple(_BUILTIN_TRAIN[:3]),
    "6T": tuple(_BUILTIN_TRAIN[:6]),
    "9T": tuple(_BUILTIN_TRAIN[:9]),
    "12T": tuple(_BUILTIN_TRAIN[:12]),
    "15T": tuple(_BUILTIN_TRAIN),
    "Test": ("oval", "redwood", "sequoia"),
}
"""Built-in splits with the paper's nesting (12 train, 3 more train, 3 test incl. an oval)."""


MIN_EPISODE_S: dict[str, float] = {"redwood": 150.0, "sequoia": 180.0}
"""Shortest finetuning episode, s, in which a lap from rest can be timed on a built-in test
track: ~1.45x the reference driver's lap from rest in the target simulator (`cli.py drive
--track T --dynamics target --laps 1`, 2026-12-15: oval 69.35 s, redwood 101.62 s, sequoia
118.48 s; sequoia's dusty surface ~7 % slower), as the `default` preset's 100 s is 1.44x the
oval's. With 100 s the driver itself times no lap of redwood (3,950 of 4,075 m) or sequoia
(4,417 of 5,478 m), so every method's best lap there would be 'Fail' by construction
(reference/experiments.md, Results). Tracks not listed: no floor known."""


def builtin_track_names() -> list[str]:
    """All built-in track names: training order first, then the test tracks."""
    return list(_BUILTIN_TRAIN) + list(BUILTIN_SPLITS["Test"])
