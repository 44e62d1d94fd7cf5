"""The machine a measurement ran on, as a record and as one printable line.

The CPU comes from :func:`jaxfx.xla.cpu_info` (``/proc/cpuinfo`` read once, there); the rest
from jax, the process (its loaded allocator, ``XLA_FLAGS``) and :mod:`platform`.
``scripts/benchlib.py`` prints and records the same (docs/design.md#reports).
"""

from __future__ import annotations

import os
import platform
from typing import Any

import jax

from jaxfx import xla

__all__ = ["machine_info", "machine_line", "load_note"]


def _allocator() -> str:
    """The malloc this process runs on: tcmalloc or jemalloc where its library is mapped (an
    ``LD_PRELOAD`` the loader could not open does not count), else glibc malloc; from
    ``LD_PRELOAD`` alone where ``/proc/self/maps`` cannot be read."""
    try:
        with open("/proc/self/maps") as f:
            loaded = f.read()
    except OSError:
        loaded = os.environ.get("LD_PRELOAD", "")
    for name in ("tcmalloc", "jemalloc"):
        if name in loaded:
            return name
    return "glibc malloc"


def machine_info() -> dict[str, Any]:
    """The machine a measurement ran on.

    Returns:
      dict: ``cpu_model``, ``cpu_id`` (vendor, family and model number, :func:`jaxfx.xla.cpu_info`),
      ``cores`` (logical), ``cores_usable`` (this process's affinity),
      ``vector_flags`` (the SIMD extensions found, :func:`jaxfx.xla.cpu_info`'s ``flags``),
      ``vector_width`` (bits), ``avx512`` (bool); ``jax``, ``jaxlib``, ``backend``,
      ``devices``, ``allocator`` (the one loaded: tcmalloc, jemalloc or glibc malloc),
      ``xla_flags`` (``XLA_FLAGS``), ``python`` and ``os``.

    Raises:
      Nothing of its own (an unreadable ``/proc/cpuinfo`` gives the :mod:`platform` model
      and no flags).
    """
    import jaxlib

    cpu = xla.cpu_info()
    alloc = _allocator()
    return {
        "cpu_model": cpu["model"],
        "cpu_id": cpu["cpu_id"],
        "cores": cpu["cores"],
        "cores_usable": len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else cpu["cores"],
        "vector_flags": list(cpu["flags"]),
        "vector_width": cpu["vector_width"],
        "avx512": "avx512f" in cpu["flags"],
        "jax": jax.__version__,
        "jaxlib": jaxlib.__version__,
        "backend": jax.default_backend(),
        "devices": [str(d.device_kind) for d in jax.devices()],
        "allocator": alloc,
        "xla_flags": os.environ.get("XLA_FLAGS", ""),
        "python": platform.python_version(),
        "os": f"{platform.system()} {platform.release()}",
    }


def machine_line(m: dict[str, Any]) -> str:
    """One printable line describing a machine record (reports and benchmarks print it).

    Args:
      m: a dict from :func:`machine_info` (or one read back from a ``report.json`` /
        ``bench.json``; ``cpu_id``, ``cores_usable``, ``vector_flags``, ``avx512`` may be
        missing).

    Returns:
      str: CPU model (and its vendor, family and model number where known), cores, AVX-512
      and SIMD flags, jax / jaxlib, backend, allocator, XLA_FLAGS.

    Raises:
      KeyError: ``m`` lacks ``cpu_model``, ``cores``, ``jax``, ``jaxlib``, ``backend``,
        ``allocator`` or ``xla_flags``.
    """
    flags = ",".join(m.get("vector_flags", [])) or "none found"
    cpu = f"{m['cpu_model']} ({m['cpu_id']})" if m.get("cpu_id") else m["cpu_model"]
    return (
        f"{cpu}, {m['cores']} logical cores ({m.get('cores_usable', m['cores'])} usable), "
        f"AVX-512 {'yes' if m.get('avx512') else 'no'} (flags: {flags}); jax {m['jax']} / jaxlib {m['jaxlib']}, "
        f"backend {m['backend']}; allocator {m['allocator']}; XLA_FLAGS={m['xla_flags'] or '(none)'}"
    )


def load_note(load: dict[str, Any] | None, cores: int) -> str:
    """The 1-minute load averages of a run (``{"start": [...], "end": [...]}``, as
    ``os.getloadavg``) and what they say about its times: a run whose load stayed within one of
    the ``cores`` it used had the machine to itself (its own threads are the load); above that
    other work shared the cores and its times are ratios between its own rows.

    Returns:
      ``""`` for no record, else e.g. ``"load average 1.3 at the start, 2.0 at the end: the run's
      own threads on otherwise idle cores"``.
    """
    if not load:
        return ""
    start, end = float(load["start"][0]), float(load["end"][0])
    text = f"load average {start:.1f} at the start, {end:.1f} at the end"
    if max(start, end) <= cores + 1:
        return text + ": the run's own threads on otherwise idle cores"
    return text + ": a shared machine, so the times are ratios between configurations"
