"""The first-start benchmark: cached by (variant, threads), V_cp against the reference machine."""

import json

import pytest

from magarro.agents import benchmark as bm


def _counting(seconds):
    calls = []

    def measure(*, variant):
        calls.append(variant)
        return variant, seconds
    return measure, calls


def test_benchmark__first_start_measures_then_cache_answers(tmp_path):
    measure, calls = _counting(bm.REFERENCE_SECONDS / 2)
    first = bm.benchmark(variant="llvm_ad_rgb", threads=2, cache_dir=tmp_path, measure_fn=measure)
    again = bm.benchmark(variant="llvm_ad_rgb", threads=2, cache_dir=tmp_path, measure_fn=measure)
    assert first.vcp == pytest.approx(2.0) and not first.cached
    assert again.cached and again.vcp == pytest.approx(2.0)
    assert calls == ["llvm_ad_rgb"]


def test_benchmark__other_threads_or_variant__measured_again(tmp_path):
    measure, calls = _counting(0.3)
    bm.benchmark(variant="llvm_ad_rgb", threads=1, cache_dir=tmp_path, measure_fn=measure)
    bm.benchmark(variant="llvm_ad_rgb", threads=2, cache_dir=tmp_path, measure_fn=measure)
    bm.benchmark(variant="scalar_rgb", threads=1, cache_dir=tmp_path, measure_fn=measure)
    assert len(calls) == 3 and len(list(tmp_path.glob("benchmark-*.json"))) == 3


@pytest.mark.parametrize("text", ["not json", "{}", json.dumps({"variant": "llvm_ad_rgb"})])
def test_benchmark__corrupt_cache__measured_again(tmp_path, text):
    bm.cache_path(tmp_path, "llvm_ad_rgb", 1).write_text(text)
    measure, calls = _counting(0.3)
    result = bm.benchmark(variant="llvm_ad_rgb", threads=1, cache_dir=tmp_path,
                          measure_fn=measure)
    assert calls and result.vcp == pytest.approx(bm.REFERENCE_SECONDS / 0.3)


def test_benchmark__cache_of_other_benchmark__measured_again(tmp_path):
    measure, calls = _counting(0.3)
    bm.benchmark(variant="llvm_ad_rgb", threads=1, cache_dir=tmp_path, measure_fn=measure)
    path = bm.cache_path(tmp_path, "llvm_ad_rgb", 1)
    record = json.loads(path.read_text())
    path.write_text(json.dumps({**record, "benchmark": "cornell 8x8"}))
    bm.benchmark(variant="llvm_ad_rgb", threads=1, cache_dir=tmp_path, measure_fn=measure)
    assert len(calls) == 2


def test_measure__tiny_real_render__positive_seconds():
    variant, seconds = bm.measure(runs=1, width=8, height=8, spp=2)
    assert seconds > 0 and variant.endswith("_rgb")
