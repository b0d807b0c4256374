"""Where savo's networks run: the one place that turns ``--device`` into a torch device and
``--threads`` into torch's thread pools.

Training (:mod:`savo.train.distributed`), inference (:mod:`savo.eval.infer`) and
the demo resolve ``auto | cpu | cuda`` here, so every command treats the option
the same way: ``auto`` is CUDA when torch sees a GPU, else the CPU; ``cuda``
without a GPU is a :class:`~savo.errors.ConfigError` before any work starts.

``savo train``, ``eval``, ``ablate`` and ``demo`` set their threads here
(:func:`set_threads`, default all cores) before the first torch operation;
0, a negative number or more than the machine's cores is a ConfigError naming
``--threads``.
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


# --------------------------------------------------------------------------- threads
def available_cores() -> int:
    """The CPU cores this process may run on (its affinity mask where the OS has one, else the CPU count)."""
    import os

    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


def default_threads() -> int:
    """All cores, shared among the processes torchrun starts on this machine (LOCAL_WORLD_SIZE)."""
    import os

    try:
        local = max(1, int(os.environ.get("LOCAL_WORLD_SIZE", "1")))
    except ValueError:
        local = 1
    return max(1, available_cores() // local)


def check_threads(n) -> int:
    """``n`` (None = :func:`default_threads`) as a thread count; ConfigError naming ``--threads`` when it is
    not a whole number from 1 to the cores this process may use."""
    from savo.errors import ConfigError

    if n is None:
        return default_threads()
    cores = available_cores()
    if isinstance(n, bool) or not isinstance(n, int) or not 1 <= n <= cores:
        raise ConfigError(f"--threads {n} is invalid: this machine gives savo {cores} "
                          f"core{'s' if cores != 1 else ''}, so pass a whole number from 1 to {cores} "
                          "or leave --threads out to use them all.")
    return n


def set_threads(n=None) -> int:
    """Make torch use ``n`` threads (None: all cores, :func:`default_threads`); return the number set.

    Call it before the first torch operation of a command: ``torch.set_num_threads``
    (intra-op) applies at once; ``torch.set_num_interop_threads`` can be set only once
    per process and only before inter-op work has started, so a later call keeps the
    inter-op pool as it is. Bad ``n``: ConfigError (:func:`check_threads`).
    """
    n = check_threads(n)
    import torch

    torch.set_num_threads(n)
    try:
        torch.set_num_interop_threads(n)
    except RuntimeError:  # already set, or inter-op work has started: it stays as it is
        pass
    return n


def thread_record() -> dict:
    """What a run records about its threads: ``{"threads", "interop_threads", "cores"}``."""
    import torch

    return {"threads": torch.get_num_threads(), "interop_threads": torch.get_num_interop_threads(),
            "cores": available_cores()}
