"""Variant choice: llvm where usable, scalar with one warning, env and option override."""

import warnings

import pytest

from magarro.render import variant


def test_choose__llvm_unusable__scalar_with_one_warning(monkeypatch):
    monkeypatch.setattr(variant, "_llvm_problem", lambda: "libLLVM 14.0 is older than 16")
    monkeypatch.setattr(variant, "_warned", False)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        assert variant._automatic() == "scalar_rgb"
        assert variant._automatic() == "scalar_rgb"
    assert len(caught) == 1 and "libLLVM 14.0" in str(caught[0].message)


def test_choose__llvm_usable__llvm_without_warning(monkeypatch):
    monkeypatch.setattr(variant, "_llvm_problem", lambda: None)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert variant._automatic() == "llvm_ad_rgb"


def test_select__unknown_variant_from_env__clear_error(monkeypatch):
    monkeypatch.setenv(variant.ENV, "llvm_ad_banana")
    with pytest.raises(variant.VariantError, match="llvm_ad_banana.*MAGARRO_VARIANT"):
        variant.select_variant()


def test_select__cuda_asked_without_gpu__clear_error():
    import drjit as dr

    if dr.has_backend(dr.JitBackend.CUDA):
        pytest.skip("a CUDA device is present")
    with pytest.raises(variant.VariantError, match="no CUDA device"):
        variant.select_variant("cuda_ad_rgb")


def test_select__no_request__keeps_the_selected_variant(cornell32):
    assert variant.select_variant() == cornell32.variant
