import pytest
import torch


@pytest.fixture(autouse=True)
def _one_thread():
    # Tiny models on a shared 2-core machine: 1 intra-op thread is several times faster (training/cli.py).
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


@pytest.fixture(autouse=True)
def _fresh_accelerate_state():
    # Accelerate keeps the precision in a process-wide singleton: after one test's fp32 run a later
    # test's `mixed_precision="bf16"` run was refused ("AcceleratorState has already been initialized").
    yield
    if torch.distributed.is_available() and torch.distributed.is_initialized():
        return  # a multi-process test owns its process group
    from accelerate.state import AcceleratorState

    AcceleratorState._reset_state(True)
