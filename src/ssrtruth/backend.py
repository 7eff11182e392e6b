"""Choose and initialise the Mitsuba / Dr.Jit variant, checking LLVM first.

Dr.Jit's LLVM backend aborts the whole process (``LLVM ERROR: Cannot select``)
when it compiles its first kernel against libLLVM < 16, which is all a stock
Debian 12 has. :func:`init` checks the version before any kernel is built and
raises :class:`~ssrtruth.exceptions.BackendError` with the fix instead.
"""

from __future__ import annotations

import os

from .exceptions import BackendError

__all__ = ["MIN_LLVM_MAJOR", "init", "variant", "array_module"]

MIN_LLVM_MAJOR = 16
_CPU_VARIANT = "llvm_ad_rgb"
_GPU_VARIANT = "cuda_ad_rgb"
_chosen: str | None = None


def _llvm_major() -> int:
    import drjit as dr

    if not dr.has_backend(dr.JitBackend.LLVM):
        return 0
    return int(dr.detail.llvm_version()[0])


def variant() -> str | None:
    """The Mitsuba variant chosen by :func:`init`, or ``None`` before it ran."""
    return _chosen


def init(prefer: str | None = None) -> str:
    """Select the Mitsuba variant once per process and return its name.

    Parameters
    ----------
    prefer : str, optional
        ``"cpu"`` or ``"gpu"``; default: the ``SSRTRUTH_DEVICE`` environment
        variable, else the GPU (CUDA) where Dr.Jit finds one, else the CPU.

    Raises
    ------
    BackendError
        If only the CPU can be used and Dr.Jit would load libLLVM < 16.
    """
    global _chosen
    if _chosen is not None:
        return _chosen
    import drjit as dr
    import mitsuba as mi

    prefer = (prefer or os.environ.get("SSRTRUTH_DEVICE", "")).lower() or None
    if prefer not in (None, "cpu", "gpu"):
        raise BackendError(f"SSRTRUTH_DEVICE={prefer!r}: expected 'cpu' or 'gpu'")
    use_gpu = prefer != "cpu" and dr.has_backend(dr.JitBackend.CUDA)
    if prefer == "gpu" and not use_gpu:
        raise BackendError("SSRTRUTH_DEVICE=gpu: Dr.Jit finds no CUDA device")
    if use_gpu:
        name = _GPU_VARIANT
    else:
        major = _llvm_major()
        if major < MIN_LLVM_MAJOR:
            found = "no libLLVM" if major == 0 else f"libLLVM {major}"
            raise BackendError(
                f"Dr.Jit found {found}; its CPU backend needs libLLVM >= {MIN_LLVM_MAJOR} "
                "(run `make setup`, or `apt-get install libllvm19`, or point "
                "DRJIT_LIBLLVM_PATH at a newer libLLVM.so)"
            )
        name = _CPU_VARIANT
    mi.set_variant(name)
    _chosen = name
    return name


def array_module():
    """The Dr.Jit array namespace of the chosen variant (``drjit.cuda`` or ``drjit.llvm``).

    Runs :func:`init` first, so the LLVM check happens before any kernel.
    """
    name = init()
    if name.startswith("cuda"):
        import drjit.cuda as module
    else:
        import drjit.llvm as module
    return module
