"""``MGDRAKE_TORCH_THREADS``: parsed once, a clear error for bad values, applied to torch."""

import pytest
import torch

from mgdrake.torch_threads import (
    TORCH_THREADS_ENV,
    TorchThreads,
    TorchThreadsError,
    UseTorchThreads,
)


def test_default_is_one_thread(monkeypatch):
    monkeypatch.delenv(TORCH_THREADS_ENV, raising=False)
    assert TorchThreads() == 1


@pytest.mark.parametrize("text", ["0", "-2", "two", "1.5", ""])
def test_bad_values_are_rejected_with_the_variable_named(monkeypatch, text):
    monkeypatch.setenv(TORCH_THREADS_ENV, text)
    with pytest.raises(TorchThreadsError, match=TORCH_THREADS_ENV):
        TorchThreads()


def test_use_torch_threads_sets_torch(monkeypatch):
    before = torch.get_num_threads()
    try:
        monkeypatch.setenv(TORCH_THREADS_ENV, "2")
        assert UseTorchThreads() == 2
        assert torch.get_num_threads() == 2
        monkeypatch.setenv(TORCH_THREADS_ENV, "1")
        assert UseTorchThreads() == 1
        assert torch.get_num_threads() == 1
    finally:
        torch.set_num_threads(before)
