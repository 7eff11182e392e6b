import pytest

from ssrtruth import backend
from ssrtruth.exceptions import BackendError

pytestmark = pytest.mark.mitsuba  # backend.init and _llvm_major import Dr.Jit and Mitsuba


def test_old_llvm_stops_with_a_clear_message(monkeypatch):
    monkeypatch.setattr(backend, "_chosen", None)
    monkeypatch.setattr(backend, "_llvm_major", lambda: 15)
    monkeypatch.setenv("SSRTRUTH_DEVICE", "cpu")
    with pytest.raises(BackendError, match=r"libLLVM 15; its CPU backend needs libLLVM >= 16"):
        backend.init()


def test_missing_llvm_is_named(monkeypatch):
    monkeypatch.setattr(backend, "_chosen", None)
    monkeypatch.setattr(backend, "_llvm_major", lambda: 0)
    monkeypatch.setenv("SSRTRUTH_DEVICE", "cpu")
    with pytest.raises(BackendError, match="found no libLLVM"):
        backend.init()


def test_this_machine_has_a_usable_llvm():
    # `make setup` installs libllvm19 where needed; the suite runs on what it set up.
    assert backend._llvm_major() >= backend.MIN_LLVM_MAJOR
