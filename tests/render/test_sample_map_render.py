"""A sample map through the pixel kernel: samples per pixel as data, weights that keep the film's
filter, both halves exact, the one kernel."""

import numpy as np
import pytest

from magarro.render.metrics import relmse
from magarro.render.pixel_kernel import (
    build_kernels, count_kernels, kernel_history_on, pixel_table, render_sums,
)
from magarro.ontology.rectangle import Rectangle
from magarro.render.sample_sums import (
    W, W1, SumsAccumulator, estimated_relmse, pixel_error, resolve,
)
from magarro.render.scene import load_scene
from magarro.scenes import Baseline

WIDTH, HEIGHT = 32, 24


@pytest.fixture(scope="module")
def cornell():
    return load_scene("cornell", width=WIDTH, height=HEIGHT, baseline=Baseline(spp=16, max_depth=6))


@pytest.fixture(scope="module")
def reference(cornell):
    return resolve(cornell.render_sums([Rectangle(0, 0, WIDTH, HEIGHT)], spp=1024, seed=999,
                                       max_depth=6, rr_depth=5).data)


def _step(low, high):
    """Per pixel of the whole image: `low` samples left of x = 16, `high` from it on."""
    xs = pixel_table([Rectangle(0, 0, WIDTH, HEIGHT)], WIDTH) % WIDTH
    return np.where(xs < WIDTH // 2, low, high)


def _columns(data, channel):
    return data[4:-4, :, channel].mean(axis=0)[4:-4]     # per column, off the border


def test_render_sums__map_with_a_10_to_1_step__weight_flat_across_the_step(cornell):
    # 4 samples left, 40 right, in one pass: each sample weighs spp / n, so the splat weight
    # per unit area (all samples, and each half) is the same on both sides and across the step
    # (bands of 4 columns, 3 seeds: a 4-sample half is 2 samples a pixel, noisy per column);
    # and the samples are where the map put them: the left's error is about 10x the right's
    counts = _step(4, 40)
    total = None
    for seed in (3, 4, 5):
        sums = cornell.render_sums([Rectangle(0, 0, WIDTH, HEIGHT)], spp=8, seed=seed, max_depth=6,
                                   rr_depth=5, counts=counts)
        assert sums.uniform_for == "" and sums.samples == counts.sum() and sums.density == 8
        total = sums.data if total is None else total + sums.data
        error = pixel_error(sums.data)[4:-4]
        assert error[:, 4:12].mean() > 4 * error[:, 20:28].mean()
    for channel in (W, W1):
        bands = _columns(total, channel).reshape(-1, 4).mean(axis=1)
        assert np.abs(bands / bands.mean() - 1).max() < 0.06, (channel, bands)
    assert _columns(total, W1).mean() == pytest.approx(_columns(total, W).mean() / 2, rel=0.02)


def test_render_sums__step_unweighted__leans_to_the_dense_side(cornell):
    # the same samples as two uniform renders of weight 1 (what a map without its weights
    # would be): the weight steps 10x within the filter's reach (the bias the weights remove)
    total = SumsAccumulator(WIDTH, HEIGHT)
    for i, (r, n) in enumerate(((Rectangle(0, 0, 16, HEIGHT), 4), (Rectangle(16, 0, 16, HEIGHT), 40))):
        sums = cornell.render_sums([r], spp=n, seed=70 + i, max_depth=6, rr_depth=5)
        total.add(sums.region, sums.data)
    steep = _columns(total.data, W)
    assert steep[-4:].mean() > 6 * steep[:4].mean()


def test_render_sums__map__same_image_as_uniform_within_noise(cornell, reference):
    # over 8 seeds, a 10:1 map is unbiased (each side's mean brightness within 3 standard
    # errors of the reference's, as uniform sampling's is) and its error is what its samples
    # predict (its halves' estimate within 1.5x of the measured, medians)
    counts = _step(4, 40)
    ratios, uniform, errors = [], [], []
    for seed in range(8):
        sums = cornell.render_sums([Rectangle(0, 0, WIDTH, HEIGHT)], spp=22, seed=200 + seed,
                                   max_depth=6, rr_depth=5, counts=counts)
        image = sums.image()
        ratios.append([image[:, :16].mean() / reference[:, :16].mean(),
                       image[:, 16:].mean() / reference[:, 16:].mean()])
        errors.append((estimated_relmse(sums.data), relmse(reference, image)))
        plain = cornell.render_sums([Rectangle(0, 0, WIDTH, HEIGHT)], spp=22, seed=400 + seed,
                                    max_depth=6, rr_depth=5).image()
        uniform.append([plain[:, :16].mean() / reference[:, :16].mean(),
                        plain[:, 16:].mean() / reference[:, 16:].mean()])
    for side in (0, 1):
        for runs in (ratios, uniform):
            values = np.array(runs)[:, side]
            error = values.std(ddof=1) / np.sqrt(len(values))
            assert abs(values.mean() - 1) < 3 * error + 0.005, (side, values)
    estimate, measured = np.median([e[0] for e in errors]), np.median([e[1] for e in errors])
    assert measured / 1.5 < estimate < measured * 1.5, errors


def _kernels_launched():
    """The hashes of the JIT kernels launched since the last call (drjit's history; a kernel
    from drjit's disk cache counts as not compiled, its hash tells it apart)."""
    import drjit as dr

    return [k["hash"] for k in dr.kernel_history() if k.get("type") == dr.KernelType.JIT]


def test_render_sums__maps_of_any_counts__no_new_kernel(cornell):
    # build_kernels compiles a depth's two kernels (those of its two-lane renders); maps of
    # other counts, sizes and seeds, and uniform renders between them, launch only those two
    kernel_history_on()
    count_kernels()
    assert build_kernels(cornell, max_depth=4, rr_depth=2) <= 2
    pair = [Rectangle(0, 0, 2, 1)]
    cornell.render_sums(pair, spp=2, seed=0, max_depth=4, rr_depth=2)
    cornell.render_sums(pair, spp=2, seed=0, max_depth=4, rr_depth=2, counts=np.full(2, 2))
    built = _kernels_launched()
    assert len(set(built)) == 2
    rng = np.random.default_rng(1)
    for i, r in enumerate([Rectangle(3, 4, 7, 5), Rectangle(0, 0, WIDTH, HEIGHT), Rectangle(20, 1, 12, 23)]):
        counts = rng.integers(2, 30, r.size)
        cornell.render_sums([r], spp=8, seed=10 + i, max_depth=4, rr_depth=2, counts=counts)
        cornell.render_sums([r], spp=3 + i, seed=20 + i, max_depth=4, rr_depth=2)
        render_sums(cornell, [r], spp=40, seed=30 + i, max_depth=4, rr_depth=2, lanes=512,
                    counts=counts)
        again = _kernels_launched()
        assert len(again) >= 3 and set(again) <= set(built), (r, again, built)


def test_render_sums__map_split_over_launches__same_weights_and_samples(cornell):
    # a lane budget forcing several launches: each pixel's samples numbered on across them
    counts = _step(4, 40)
    split = render_sums(cornell, [Rectangle(0, 0, WIDTH, HEIGHT)], spp=22, seed=5, max_depth=6,
                        rr_depth=5, counts=counts, lanes=4000)
    whole = cornell.render_sums([Rectangle(0, 0, WIDTH, HEIGHT)], spp=22, seed=6, max_depth=6,
                                rr_depth=5, counts=counts)
    for channel in (W, W1):
        assert split.data[..., channel].sum() == pytest.approx(whole.data[..., channel].sum(),
                                                               rel=0.01)


def test_render_sums__bad_map__clear_error(cornell):
    rect = Rectangle(0, 0, 4, 4)
    with pytest.raises(ValueError, match="16 pixels"):
        cornell.render_sums([rect], spp=4, seed=0, max_depth=6, rr_depth=5, counts=np.full(3, 4))
    with pytest.raises(ValueError, match=r"\[2, "):
        cornell.render_sums([rect], spp=4, seed=0, max_depth=6, rr_depth=5, counts=np.ones(16))


STRATIFIED = """<scene version="3.0.0">
  <integrator type="path"><integer name="max_depth" value="4"/></integrator>
  <sensor type="perspective">
    <transform name="to_world"><lookat origin="0,0,4" target="0,0,0" up="0,1,0"/></transform>
    <sampler type="stratified"><integer name="sample_count" value="16"/></sampler>
    <film type="hdrfilm"><integer name="width" value="16"/><integer name="height" value="12"/></film>
  </sensor>
  <emitter type="constant"/>
  <shape type="sphere"/>
</scene>
"""


def test_render_sums__map_on_a_stratified_sampler__its_mean_uniformly_same_density(tmp_path):
    # a stratified sampler's strata are a pixel's lanes (lane // spp): a map would break them,
    # so it renders the map's mean for every pixel, says why, and keeps the weight per unit area
    path = tmp_path / "stratified.xml"
    path.write_text(STRATIFIED)
    scene = load_scene(path)
    rect = Rectangle(0, 0, 16, 12)
    counts = np.where(np.arange(rect.size) % 16 < 8, 4, 12)
    sums = scene.render_sums([rect], spp=4, seed=1, max_depth=4, rr_depth=5, weight=2.0,
                             counts=counts)
    plain = scene.render_sums([rect], spp=8, seed=1, max_depth=4, rr_depth=5, weight=1.0)
    assert "StratifiedSampler" in sums.uniform_for and sums.spp == 8
    assert sums.density == pytest.approx(8.0) and plain.density == pytest.approx(8.0)
    assert sums.data[..., W].sum() == pytest.approx(plain.data[..., W].sum(), rel=1e-5)


def test_render_sums__equal_map_and_uniform__same_weights_same_image(cornell, reference):
    # the two kernels (arithmetic lanes; a uint32 a lane) render the same estimator: a map of
    # equal counts gives a uniform render's weight sums (all, odd half) and its error
    rect = Rectangle(0, 0, WIDTH, HEIGHT)
    uniform = cornell.render_sums([rect], spp=16, seed=41, max_depth=6, rr_depth=5)
    mapped = cornell.render_sums([rect], spp=16, seed=42, max_depth=6, rr_depth=5,
                                 counts=np.full(rect.size, 16))
    for channel in (W, W1):
        assert mapped.data[..., channel].sum() == pytest.approx(uniform.data[..., channel].sum(),
                                                                rel=0.01)
    assert uniform.samples == mapped.samples == 16 * rect.size
    assert uniform.density == mapped.density == 16
    ratio = relmse(reference, mapped.image()) / relmse(reference, uniform.image())
    assert 0.7 < ratio < 1.4, ratio
