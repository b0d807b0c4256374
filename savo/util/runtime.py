"""Where savo's networks run: the one place that turns ``--device`` into a torch device and
``--threads`` into torch's thread pools.

Training (:mod:`savo.train.distributed`), inference (:mod:`savo.eval.infer`) and
the demo resolve ``auto | cpu | cuda`` here, so every command treats the option
the same way: ``auto`` is CUDA when torch sees a GPU, else the CPU; ``cuda``
without a GPU is a :class:`~savo.errors.ConfigError` before any work starts.

``savo train``, ``eval``, ``ablate`` and ``demo`` set their threads here
(:func:`set_threads`) before the first torch operation; 0, a negative number
or more than the machine's cores is a ConfigError naming ``--threads``.
Without ``--threads`` the machine decides (:func:`resolve_threads`):
OMP_NUM_THREADS, else MKL_NUM_THREADS (the variables torch itself reads), else
SLURM_CPUS_PER_TASK, else every core, the last two shared among the processes
torchrun starts on the machine (LOCAL_WORLD_SIZE); counts above the cores
this process may use are capped at them.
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


#: Environment variables that set the thread count, in the order they are honoured (module docstring).
THREAD_VARIABLES = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "SLURM_CPUS_PER_TASK")


def _env_count(name: str) -> "int | None":
    """The positive count an environment variable gives (OpenMP's ``4,2`` nesting: its first level), None when
    unset or empty; ConfigError naming the variable when it is not a positive whole number."""
    import os

    from savo.errors import ConfigError

    text = os.environ.get(name, "").strip()
    if not text:
        return None
    first = text.split(",")[0].strip()
    if not first.isdigit() or int(first) < 1:
        raise ConfigError(f"{name}={text!r} is not a positive whole number of threads; set it to e.g. 1, unset "
                          "it, or pass --threads.")
    return int(first)


def _local_processes() -> int:
    import os

    try:
        return max(1, int(os.environ.get("LOCAL_WORLD_SIZE", "1")))
    except ValueError:
        return 1


def resolve_threads(n=None) -> "tuple[int, str]":
    """(thread count, what decided it) for ``--threads n`` (None: the machine, module docstring).

    The source is ``--threads``, ``OMP_NUM_THREADS=4`` (or another variable, with ``, capped at the N cores
    this process may use`` when it asks for more), or ``all N cores`` (``/ LOCAL_WORLD_SIZE=k`` under torchrun).
    """
    if n is not None:
        return check_threads(n), "--threads"
    cores, local = available_cores(), _local_processes()
    shared = f" / LOCAL_WORLD_SIZE={local}" if local > 1 else ""
    for name in THREAD_VARIABLES:
        count = _env_count(name)
        if count is None:
            continue
        source = f"{name}={count}"
        if name == "SLURM_CPUS_PER_TASK":
            count, source = max(1, count // local), source + shared
        if count > cores:
            count, source = cores, f"{source}, capped at the {cores} cores this process may use"
        return count, source
    return max(1, cores // local), f"all {cores} cores{shared}"


def default_threads() -> int:
    """The thread count without ``--threads`` (:func:`resolve_threads`)."""
    return resolve_threads(None)[0]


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
    """Make torch use ``n`` threads (None: as the machine says, :func:`resolve_threads`); return the number set.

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


def thread_record(requested=None) -> dict:
    """What a run records about its threads: ``{"threads", "threads_from", "interop_threads", "cores"}``.

    ``threads_from`` says what decided torch's count: the source :func:`resolve_threads` gives for
    ``requested`` (the run's ``--threads``) when torch runs that many, else ``torch.set_num_threads``
    (the caller of the library set torch's threads itself).
    """
    import torch

    count, source = resolve_threads(requested)
    threads = torch.get_num_threads()
    return {"threads": threads, "threads_from": source if threads == count else "torch.set_num_threads",
            "interop_threads": torch.get_num_interop_threads(), "cores": available_cores()}
