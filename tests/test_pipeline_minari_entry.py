"""`--buffer.datasets` names a Minari dataset without the minari extra installed: a clear
error naming the entry and the extra, not "no manifest" (issue 20). With the extra, the
import itself is tested in tests/test_minari.py."""

import importlib.util

import pytest

from pia.pipeline.buffer import external_datasets
from pia.pipeline.config import BufferConfig


@pytest.mark.skipif(importlib.util.find_spec("minari") is not None, reason="minari installed")
def test_minari_directory_without_the_extra_names_it(tmp_path):
    (tmp_path / "ds" / "data").mkdir(parents=True)
    (tmp_path / "ds" / "data" / "metadata.json").write_text("{}")
    with pytest.raises(ValueError, match=r"buffer.datasets: .*ds.*pia\[minari\]"):
        external_datasets(BufferConfig(datasets=(str(tmp_path / "ds"),)))


def test_a_folder_that_is_no_dataset_keeps_its_message(tmp_path):
    (tmp_path / "empty").mkdir()
    with pytest.raises(FileNotFoundError, match="is not a pia dataset"):
        external_datasets(BufferConfig(datasets=(str(tmp_path / "empty"),)))
