"""The pixel kernel: exact sample sums through the scene's own integrator, one kernel per depth."""

import numpy as np
import pytest

from magarro.render.metrics import relmse
from magarro.render.pixel_kernel import (
    count_kernels, kernel_history_on, pass_seed, pixel_table, reach, render_sums,
)
from magarro.ontology.rectangle import Rectangle
from magarro.render.sample_sums import (
    CHANNELS, W, W1, SumsAccumulator, estimated_relmse, halves, resolve,
)
from magarro.render.scene import load_scene
from magarro.scenes import Baseline


@pytest.fixture(scope="module")
def cornell():
    return load_scene("cornell", width=32, height=24, baseline=Baseline(spp=16, max_depth=6))


@pytest.fixture(scope="module")
def reference(cornell):
    return resolve(cornell.render_sums([Rectangle(0, 0, 32, 24)], spp=1024, seed=999, max_depth=6,
                                       rr_depth=5).data)


def test_pixel_table__two_rects__row_major_indices():
    table = pixel_table([Rectangle(1, 0, 2, 1), Rectangle(0, 2, 1, 2)], width=4)
    assert table.tolist() == [1, 2, 8, 12] and table.dtype == np.uint32


def test_pass_seed__passes_and_tasks__distinct():
    seeds = {pass_seed(s, i) for s in range(20) for i in range(20)}
    assert len(seeds) == 400 and all(0 <= s < 2**32 for s in seeds)


def test_render_sums__whole_image__error_as_mi_render_within_noise(cornell, reference):
    # the same samples per pixel through our kernel and through mi.render: relMSE against a
    # 1024-spp reference agree (medians of three seeds within 25%); means within 2%
    ours, plain = [], []
    for seed in (1, 2, 3):
        sums = cornell.render_sums([Rectangle(0, 0, 32, 24)], spp=16, seed=seed, max_depth=6, rr_depth=5)
        ours.append(relmse(reference, sums.image()))
        plain.append(relmse(reference, cornell.render(spp=16, max_depth=6, seed=seed)))
        assert sums.image().mean() == pytest.approx(reference.mean(), rel=0.05)
    ratio = np.median(ours) / np.median(plain)
    assert 0.75 < ratio < 1.33, (ours, plain)
    plain_mean = cornell.render(spp=256, max_depth=6, seed=7).mean()
    assert reference.mean() == pytest.approx(plain_mean, rel=0.02)


def test_render_sums__tasks_added__seamless_as_one_render(cornell, reference):
    # four tasks' sums added: every pixel gets the weight of a whole-image render (no seam at
    # the tasks' edges, no margin), and the error equals a whole render's at those samples
    rects = [Rectangle(0, 0, 13, 10), Rectangle(13, 0, 19, 10), Rectangle(0, 10, 20, 14), Rectangle(20, 10, 12, 14)]
    total = SumsAccumulator(32, 24)
    for i, r in enumerate(rects):
        sums = cornell.render_sums([r], spp=32, seed=40 + i, max_depth=6, rr_depth=5)
        assert sums.region == r.grown(reach(cornell.filter_radius), 32, 24)
        total.add(sums.region, sums.data)
    whole = cornell.render_sums([Rectangle(0, 0, 32, 24)], spp=32, seed=77, max_depth=6, rr_depth=5)
    inner = (slice(3, -3), slice(3, -3))     # away from the image border (fewer splats there)
    ratio = total.data[..., W][inner] / whole.data[..., W][inner]
    # per pixel the weight is random (sample positions); per column and row across a seam its
    # mean is that of a whole render: a missing margin would drop it by a third at the seam
    assert np.abs(ratio.mean(axis=0) - 1).max() < 0.06, ratio.mean(axis=0)
    assert np.abs(ratio.mean(axis=1) - 1).max() < 0.06, ratio.mean(axis=1)
    assert abs(ratio.mean() - 1) < 0.02
    assert relmse(reference, total.image()) < 1.3 * relmse(reference, whole.image())
    assert total.uncovered.sum() == 0


def _kernels_launched():
    """Hashes of the JIT kernels launched since the last call (a kernel read from drjit's disk
    cache counts as not compiled: its hash tells it apart)."""
    import drjit as dr

    return [k["hash"] for k in dr.kernel_history() if k.get("type") == dr.KernelType.JIT]


def test_render_sums__new_rects_spp_seeds__no_new_kernel(cornell):
    # the first uniform render of a depth launches its kernel; any other rectangle, size,
    # offset, spp, seed, several rectangles or a split into launches reuses it
    kernel_history_on()
    count_kernels()                   # what earlier tests left in the history
    cornell.render_sums([Rectangle(0, 0, 2, 2)], spp=1, seed=0, max_depth=5, rr_depth=3)
    first = _kernels_launched()
    assert len(first) == 1
    for i, (rects, spp, lanes) in enumerate([([Rectangle(3, 4, 7, 5)], 3, None),
                                             ([Rectangle(20, 1, 12, 23)], 8, None),
                                             ([Rectangle(0, 0, 32, 24)], 2, None),
                                             ([Rectangle(0, 0, 5, 5), Rectangle(9, 9, 3, 4)], 5, None),
                                             ([Rectangle(0, 0, 32, 24)], 9, 1000)]):
        render_sums(cornell, rects, spp=spp, seed=100 + i, max_depth=5, rr_depth=3, lanes=lanes)
        again = _kernels_launched()
        assert again and set(again) == set(first), (rects, spp, again)


def test_render_sums__one_lane__a_kernel_of_its_own(cornell):
    # drjit makes a one-element array a scalar: a launch of one lane (one pixel, one sample)
    # traces a different kernel, which is why build_kernels renders two lanes
    kernel_history_on()
    count_kernels()
    cornell.render_sums([Rectangle(0, 0, 2, 1)], spp=2, seed=0, max_depth=3, rr_depth=2)
    built = set(_kernels_launched())
    assert len(built) == 1
    cornell.render_sums([Rectangle(5, 5, 1, 1)], spp=1, seed=1, max_depth=3, rr_depth=2)
    assert not set(_kernels_launched()) & built
    cornell.render_sums([Rectangle(5, 5, 1, 1)], spp=2, seed=1, max_depth=3, rr_depth=2)
    assert set(_kernels_launched()) <= built


def test_render_sums__bad_input__clear_error(cornell):
    with pytest.raises(ValueError, match="outside"):
        cornell.render_sums([Rectangle(30, 0, 4, 4)], spp=1, seed=0, max_depth=6, rr_depth=5)
    with pytest.raises(ValueError, match="spp"):
        cornell.render_sums([Rectangle(0, 0, 4, 4)], spp=0, seed=0, max_depth=6, rr_depth=5)
    with pytest.raises(ValueError, match="no rectangle"):
        cornell.render_sums([], spp=1, seed=0, max_depth=6, rr_depth=5)


def test_render_sums__many_passes__same_as_one(cornell, reference):
    # a lane budget that forces 16 passes of 2 spp: same expected image, same error
    from magarro.render.pixel_kernel import render_sums

    split = render_sums(cornell, [Rectangle(0, 0, 32, 24)], spp=32, seed=5, max_depth=6, rr_depth=5,
                        lanes=32 * 24 * 2)
    whole = render_sums(cornell, [Rectangle(0, 0, 32, 24)], spp=32, seed=6, max_depth=6, rr_depth=5)
    assert split.data[..., W].sum() == pytest.approx(whole.data[..., W].sum(), rel=0.01)
    assert relmse(reference, split.image()) < 1.4 * relmse(reference, whole.image())


@pytest.mark.parametrize("spp", [4, 32])
def test_estimated_relmse__from_the_halves__near_measured(cornell, reference, spp):
    # the difference of the two halves predicts the error against a reference (the reference's
    # own error, a quarter of a 256-spp image's, taken off) within a factor 1.5
    sums = cornell.render_sums([Rectangle(0, 0, 32, 24)], spp=spp, seed=11, max_depth=6, rr_depth=5)
    own = estimated_relmse(cornell.render_sums([Rectangle(0, 0, 32, 24)], spp=1024, seed=12,
                                               max_depth=6, rr_depth=5).data)
    measured = relmse(reference, sums.image()) - own
    estimate = estimated_relmse(sums.data)
    assert measured / 1.5 < estimate < measured * 1.5, (estimate, measured)


def test_render_sums__halves__equal_weight_and_both_unbiased(cornell, reference):
    sums = cornell.render_sums([Rectangle(0, 0, 32, 24)], spp=64, seed=3, max_depth=6, rr_depth=5)
    odd = sums.data[..., W1].sum()
    assert odd == pytest.approx(sums.data[..., W].sum() / 2, rel=0.02)
    image, even, odd_image = halves(sums.data)
    assert even.mean() == pytest.approx(reference.mean(), rel=0.04)
    assert odd_image.mean() == pytest.approx(reference.mean(), rel=0.04)


def test_sums_accumulator__nonfinite_or_wrong_shape__refused_nothing_added():
    total = SumsAccumulator(8, 8)
    bad = np.zeros((2, 2, CHANNELS), dtype=np.float32)
    bad[0, 0, 0] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        total.add(Rectangle(0, 0, 2, 2), bad)
    with pytest.raises(ValueError, match="shape"):
        total.add(Rectangle(0, 0, 2, 2), np.zeros((3, 2, CHANNELS)))
    with pytest.raises(ValueError, match="outside"):
        total.add(Rectangle(7, 7, 2, 2), np.zeros((2, 2, CHANNELS)))
    assert not total.data.any() and total.uncovered.all()


def test_sums_from_npy__pickle_or_wrong_channels__value_error():
    import io

    from magarro.render.sample_sums import array_to_npy, sums_from_npy

    good = np.ones((2, 3, CHANNELS), dtype=np.float32)
    assert sums_from_npy(array_to_npy(good), shape=(2, 3)).shape == (2, 3, CHANNELS)
    with pytest.raises(ValueError, match="expected"):
        sums_from_npy(array_to_npy(good), shape=(3, 2))
    with pytest.raises(ValueError, match="float32"):
        sums_from_npy(array_to_npy(np.ones((2, 3, 3), dtype=np.float32)))
    buffer = io.BytesIO()
    np.save(buffer, np.array([{"a": 1}], dtype=object), allow_pickle=True)
    with pytest.raises(ValueError, match="not a .npy"):
        sums_from_npy(buffer.getvalue())


def test_resolve__no_weight__black_not_nan():
    data = np.zeros((2, 2, CHANNELS))
    data[0, 0] = [2.0, 4.0, 6.0, 2.0, 1.0, 2.0, 3.0, 1.0]
    image = resolve(data)
    assert image[0, 0].tolist() == [1.0, 2.0, 3.0] and not image[1:].any() and np.isfinite(image).all()


def test_render_sums__neighbours_with_different_samples__weight_k_over_spp_flat_across_edge(cornell):
    # tasks of 8 and 128 spp side by side: weighted K/spp, the splat weight per pixel is the same
    # on both sides and across the edge (the film's filter, unbiased); unweighted, the pixels at
    # the edge lean to the denser side (their weight steps 16x within the filter's reach)
    left, right = Rectangle(0, 0, 16, 24), Rectangle(16, 0, 16, 24)

    def weights(weighted):
        total = SumsAccumulator(32, 24)
        for i, (r, spp) in enumerate(((left, 8), (right, 128))):
            sums = cornell.render_sums([r], spp=spp, seed=60 + i, max_depth=6, rr_depth=5,
                                       weight=64 / spp if weighted else 1.0)
            total.add(sums.region, sums.data)
        return total.data[4:-4, :, W].mean(axis=0)      # per column, rows off the border

    flat = weights(True)[4:-4]
    assert np.abs(flat / flat.mean() - 1).max() < 0.08, flat
    steep = weights(False)[4:-4]
    assert steep[-4:].mean() > 8 * steep[:4].mean()


def test_render_sums__weight__scales_sums_image_unchanged(cornell):
    one = cornell.render_sums([Rectangle(0, 0, 8, 8)], spp=4, seed=5, max_depth=6, rr_depth=5)
    half = cornell.render_sums([Rectangle(0, 0, 8, 8)], spp=4, seed=5, max_depth=6, rr_depth=5,
                               weight=0.5)
    assert np.allclose(half.data, one.data * 0.5, rtol=1e-5, atol=1e-7)
    assert np.allclose(half.image(), one.image(), rtol=1e-5, atol=1e-6)
    with pytest.raises(ValueError, match="weight"):
        cornell.render_sums([Rectangle(0, 0, 8, 8)], spp=4, seed=5, max_depth=6, rr_depth=5, weight=0)


def test_render_sums__particle_tracer__split_by_samples_over_the_whole_image():
    # ptracer splats anywhere on the film: a task is its share of samples of the whole image
    # (mi.render, two halves); the tasks' sums add to the brightness of plain Mitsuba
    from tests.scenes.conftest import scene_path

    scene = load_scene(scene_path("particle_lights"), width=24, height=16)
    depth, rr = scene.baseline.max_depth, scene.baseline.rr_depth
    total = SumsAccumulator(24, 16)
    for i, r in enumerate([Rectangle(0, 0, 12, 16), Rectangle(12, 0, 12, 16)]):
        sums = scene.render_sums([r], spp=64, seed=i, max_depth=depth, rr_depth=rr)
        assert sums.split_by_samples == 32 and sums.region == Rectangle(0, 0, 24, 16)
        total.add(sums.region, sums.data)
    assert total.data[..., W].min() == pytest.approx(64) and total.data[..., W1].min() == 32
    plain = scene.render(spp=256, max_depth=depth, seed=9)
    assert total.image().mean() == pytest.approx(plain.mean(), rel=0.05)
