"""Flat-file transition store: a dataset is a directory of `manifest.json` + one `.npy` per
field (reference/store.md). Write with DatasetWriter, read with Dataset.open (memory-mapped),
sample with TransitionSampler / SequenceSampler / BalancedSampler. Damaged files and refused
input raise DatasetError (a ValueError naming the file or argument)."""

from pia.store.dataset import Dataset, DatasetView, EpisodeTable, subsample
from pia.store.samplers import BalancedSampler, SequenceSampler, TransitionSampler
from pia.store.schema import SCHEMA_VERSION, DatasetError, DatasetMeta, field_table
from pia.store.writer import DatasetWriter

__all__ = [
    "SCHEMA_VERSION",
    "BalancedSampler",
    "Dataset",
    "DatasetError",
    "DatasetMeta",
    "DatasetView",
    "DatasetWriter",
    "EpisodeTable",
    "SequenceSampler",
    "TransitionSampler",
    "field_table",
    "subsample",
]
