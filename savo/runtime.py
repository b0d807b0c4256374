"""Where savo's networks run: the one place that turns ``--device`` into a torch device.

Training (:mod:`savo.train.distributed`), inference (:mod:`savo.eval.infer`) and
the demo resolve ``auto | cpu | cuda`` here, so every command treats the option
the same way: ``auto`` is CUDA when torch sees a GPU, else the CPU; ``cuda``
without a GPU is a :class:`~savo.errors.ConfigError` before any work starts.
"""

from __future__ import annotations

DEVICES = ("auto", "cpu", "cuda")


def resolve_device(name: str = "auto", local_rank: int = 0):
    """The ``torch.device`` for ``name`` (``auto``, ``cpu``, ``cuda`` or ``cuda:N``).

    ``cuda`` picks this process's GPU (``local_rank`` modulo the GPU count, as
    under torchrun); ``cuda:N`` is taken as given.
    """
    import torch

    from savo.errors import ConfigError

    if name == "auto":
        name = "cuda" if torch.cuda.is_available() else "cpu"
    if name.startswith("cuda"):
        if not torch.cuda.is_available():
            raise ConfigError(f"--device {name} was asked for but torch sees no CUDA GPU; "
                              "pass --device cpu or install a CUDA build of torch.")
        if name == "cuda":
            return torch.device("cuda", local_rank % torch.cuda.device_count())
        return torch.device(name)
    if name != "cpu":
        raise ConfigError(f"--device {name!r} is not a device savo knows; pass one of {', '.join(DEVICES)}.")
    return torch.device("cpu")
