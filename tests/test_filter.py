"""Particle filter: accuracy against the Kalman steady state, robustness, resamplers, determinism."""
import math

import numpy as np
import pytest

from jam_agent.encoding import encode, input_dim
from jam_agent.particle_filter import BatchedParticleFilter
from jam_sim.angles import wrap
from jam_sim.config import FilterConfig
from jam_sim.rng import fill_normal, stream_seed


def kalman_steady_std(pp: float, pm: float) -> float:
    q, r = pp * pp, pm * pm
    return math.sqrt((-q + math.sqrt(q * q + 4 * q * r)) / 2)


def test_kalman_reference_value():
    assert kalman_steady_std(0.03, 0.1) == pytest.approx(0.0508, abs=5e-5)


@pytest.mark.parametrize("resampling", ["multinomial", "systematic", "stratified"])
@pytest.mark.parametrize("pm", [0.05, 0.1, 0.2])
def test_rmse_matches_kalman_posterior(pm, resampling):
    """Random-walk bearing observed with noise p_m: RMSE after burn-in within 5 % of sqrt(P+)."""
    pp, B, M, T, burn = 0.03, 64, 2, 600, 100
    g = np.random.default_rng(int(pm * 1000))
    pf = BatchedParticleFilter(B, M, FilterConfig(resampling=resampling), bearing_noise_std=pm)
    pf.reset([stream_seed(7, 2, b) for b in range(B)])
    truth = g.uniform(-math.pi, math.pi, (B, M))
    errs = []
    for t in range(T):
        truth = wrap(truth + g.normal(0, pp, (B, M)))
        obs = wrap(truth + g.normal(0, pm, (B, M)))
        mean, var = pf.step(obs)
        assert np.all(np.isfinite(mean)) and np.all((var >= 0) & (var <= 1))
        if t >= burn:
            errs.append(wrap(mean - truth))
    rmse = float(np.sqrt(np.mean(np.square(errs))))
    ref = kalman_steady_std(pp, pm)
    assert abs(rmse - ref) / ref < 0.05, f"rmse {rmse:.4f} vs Kalman {ref:.4f}"


def test_observation_far_from_every_particle_gives_no_nan():
    pf = BatchedParticleFilter(2, 1, FilterConfig(num_particles=200, process_noise_std=0.0), bearing_noise_std=1e-4)
    pf.reset([1, 2])
    pf.particles[:] = 0.0  # every particle at 0 ...
    mean, var, w = pf.predict_update(np.array([[math.pi], [-math.pi + 1e-9]]))  # ... seeing pi
    assert np.all(np.isfinite(w)) and np.allclose(w.sum(axis=-1), 1.0)
    assert np.all(np.isfinite(mean)) and np.all(np.isfinite(var))
    pf.particles[:] = 0.0
    mean, var = pf.step(np.array([[math.pi], [3.0]]))
    assert np.all(np.isfinite(mean)) and np.all(np.isfinite(pf.particles))


def test_missing_bearing_predicts_only():
    pf = BatchedParticleFilter(1, 2, FilterConfig(num_particles=1000), bearing_noise_std=0.1)
    pf.reset([3])
    for _ in range(30):
        _, settled = pf.step(np.array([[0.5, 1.0]]))
    before = pf.particles.copy()
    mean, var = pf.step(np.array([[np.nan, 1.0]]))
    # the filter with no bearing keeps its belief (diffused by process noise), not a NaN
    assert np.isfinite(mean).all()
    assert abs(wrap(mean[0, 0] - 0.5)) < 0.1
    assert not np.array_equal(before[0, 0], pf.particles[0, 0])
    # and it grows less sure of adversary 0 (no update narrowed it), not of adversary 1 (observed)
    assert var[0, 0] > 1.2 * settled[0, 0] and var[0, 1] < 1.2 * settled[0, 1]


def test_rejects_wrong_shape_and_inf():
    pf = BatchedParticleFilter(2, 2, FilterConfig(num_particles=10), bearing_noise_std=0.1)
    pf.reset([1, 2])
    with pytest.raises(ValueError, match="shape"):
        pf.step(np.zeros((2, 3)))
    with pytest.raises(ValueError, match="finite"):
        pf.step(np.array([[0.0, np.inf], [0.0, 0.0]]))
    for huge in (1e300, -1e300, 7.0):  # 1e300 made every weight 0 and the kernel divide by zero
        with pytest.raises(ValueError, match=r"angles in \(-pi, pi\]"):
            pf.step(np.array([[0.0, huge], [np.nan, 0.0]]))
    pf.step(np.array([[np.pi, -np.pi], [np.nan, 0.0]]))  # the limits and a missing one are fine


def test_initial_particles_uniform_on_circle():
    pf = BatchedParticleFilter(4, 2, FilterConfig(num_particles=5000), bearing_noise_std=0.1)
    pf.reset([11, 12, 13, 14])
    p = pf.particles
    assert p.min() >= 0 and p.max() < 2 * math.pi
    counts, _ = np.histogram(p, bins=16, range=(0, 2 * math.pi))
    expected = p.size / 16
    chi2 = float(((counts - expected) ** 2 / expected).sum())
    assert chi2 < 45  # 15 dof: p ~ 1e-4


@pytest.mark.parametrize("resampling", ["multinomial", "systematic", "stratified"])
def test_resampling_follows_the_weights(resampling):
    """Resampled particle frequencies match the normalised weights of the update."""
    N, B = 50, 400
    pf = BatchedParticleFilter(B, 1, FilterConfig(num_particles=N, process_noise_std=0.0, resampling=resampling),
                               bearing_noise_std=0.5)
    pf.reset([stream_seed(5, 2, b) for b in range(B)])
    grid = np.linspace(0.1, 6.1, N)
    pf.particles[:] = grid
    probe = BatchedParticleFilter(1, 1, pf.cfg, bearing_noise_std=0.5)
    probe.reset([0])
    probe.particles[:] = grid
    _, _, w = probe.predict_update(np.array([[1.0]]))
    pf.step(np.full((B, 1), 1.0))
    idx = np.searchsorted(grid, pf.particles.ravel() - 1e-9)
    freq = np.bincount(idx, minlength=N) / (B * N)
    assert np.all(np.isin(np.round(pf.particles, 12), np.round(grid, 12)))
    assert np.abs(freq - w[0, 0]).max() < 0.01
    chi_expected = w[0, 0] * B * N
    keep = chi_expected > 5
    chi2 = (((freq * B * N) - chi_expected)[keep] ** 2 / chi_expected[keep]).sum()
    assert chi2 < keep.sum() + 6 * math.sqrt(2 * keep.sum())


def test_summary_is_circular_mean_and_variance():
    N = 1000
    pf = BatchedParticleFilter(1, 1, FilterConfig(num_particles=N, process_noise_std=0.0), bearing_noise_std=50.0)
    pf.reset([1])
    # nearly flat likelihood: the weights are ~uniform, so the summary is of the particles themselves
    pts = np.concatenate([np.full(N // 2, 0.1), np.full(N // 2, 2 * math.pi - 0.1)])
    pf.particles[:] = pts
    mean, var, w = pf.predict_update(np.array([[0.0]]))
    C, S = (w[0, 0] * np.cos(pts)).sum(), (w[0, 0] * np.sin(pts)).sum()
    assert mean[0, 0] == pytest.approx(math.atan2(S, C), abs=1e-9)
    assert abs(mean[0, 0]) < 1e-6  # across the 0/2pi seam, the mean is 0, not pi
    assert var[0, 0] == pytest.approx(1 - math.hypot(C, S), abs=1e-9)


def test_batch_equals_single_owners():
    cfg = FilterConfig(num_particles=300)
    g = np.random.default_rng(0)
    obs = g.uniform(-math.pi, math.pi, (20, 3, 2))
    streams = [stream_seed(s, 2, 0) for s in (4, 5, 6)]
    batch = BatchedParticleFilter(3, 2, cfg, 0.1)
    batch.reset(streams)
    singles = [BatchedParticleFilter(1, 2, cfg, 0.1) for _ in range(3)]
    for s, f in zip(streams, singles):
        f.reset([s])
    for t in range(20):
        mb, vb = batch.step(obs[t])
        for b, f in enumerate(singles):
            m1, v1 = f.step(obs[t, b:b + 1])
            assert np.array_equal(m1[0], mb[b]) and np.array_equal(v1[0], vb[b])


def test_parallel_kernel_equals_serial():
    """Mean and variance to the last bit (the variance, 1 - R of sums near N, shows any other order
    of the sums: with fastmath's reassociation the two kernels differed in 3,990 of 4,000)."""
    cfg = FilterConfig(num_particles=200)
    obs = np.random.default_rng(1).uniform(-3, 3, (10, 8, 2))
    a, b = BatchedParticleFilter(8, 2, cfg, 0.1), BatchedParticleFilter(8, 2, cfg, 0.1, parallel=True)
    a.reset(np.arange(8, dtype=np.uint64))
    b.reset(np.arange(8, dtype=np.uint64))
    for t in range(10):
        (ma, va), (mb, vb) = a.step(obs[t]), b.step(obs[t])
        assert np.array_equal(ma, mb) and np.array_equal(va, vb)
    assert np.array_equal(a.particles, b.particles)


_FILTER_OUTPUTS = """
import hashlib, sys
import numpy as np
from jam_agent.particle_filter import BatchedParticleFilter
from jam_sim.config import FilterConfig
outputs = []
for parallel in (False, True):
    f = BatchedParticleFilter(8, 2, FilterConfig(num_particles=200), 0.1, parallel=parallel)
    f.reset(np.arange(8, dtype=np.uint64))
    for bearings in np.random.default_rng(1).uniform(-3, 3, (10, 8, 2)):
        outputs += f.step(bearings)
print(hashlib.sha256(np.array(outputs).tobytes()).hexdigest())
"""


def test_a_kernel_numba_loads_from_its_cache_computes_what_a_fresh_compile_does(tmp_path):
    """numba compiles the kernels once and later processes load them from its cache (cache=True): a
    live agent, a training run and an evaluation each may hold either. With fastmath's
    reassociation the two orders of the sums differed in the last bits, and the belief inputs and
    then the actions of a best-recipe collection differed: the same seed, another trajectory."""
    import os
    import subprocess
    import sys

    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "numba"))  # empty: the first run compiles
    runs = [subprocess.run([sys.executable, "-c", _FILTER_OUTPUTS], env=env, capture_output=True, text=True,
                           timeout=300) for _ in range(2)]
    assert all(r.returncode == 0 for r in runs), runs[0].stderr[-2000:] + runs[1].stderr[-2000:]
    assert any((tmp_path / "numba").rglob("*.nbi"))  # the second run did load what the first cached
    fresh, cached = (r.stdout.split()[-1] for r in runs)
    assert fresh == cached


def test_normal_generator_statistics():
    out = np.empty(1_000_000)
    fill_normal(np.array([stream_seed(3, 0)]), 0, out)
    assert abs(out.mean()) < 5 / math.sqrt(out.size)
    assert abs(out.std() - 1) < 5 * math.sqrt(0.5 / out.size)
    # Kolmogorov-Smirnov distance against the standard normal CDF; 1.95/sqrt(n) is the 0.1 % level
    xs = np.sort(out)
    cdf = 0.5 * (1 + np.array([math.erf(x / math.sqrt(2)) for x in xs[::50]]))
    emp = np.arange(0, xs.size, 50) / xs.size
    assert np.abs(cdf - emp).max() < 1.95 / math.sqrt(out.size) + 1 / xs.size * 50
    assert abs((np.abs(out) > 3.6541528853610088).mean() - math.erfc(3.6541528853610088 / math.sqrt(2))) < 1e-4


@pytest.mark.parametrize("encoding", ["paper", "wrapped", "cossin"])
def test_encodings(encoding):
    mean = np.array([[-0.1, 3.0]])
    var = np.array([[0.2, 0.3]])
    x = encode(np.array([0.25]), mean, var, encoding)
    assert x.shape == (1, input_dim(encoding, 2)) and x.dtype == np.float32
    assert x[0, 0] == pytest.approx(0.25)
    if encoding == "paper":
        assert x[0, 1] == pytest.approx(2 * math.pi - 0.1, abs=1e-6)  # [0, 2pi): the paper's jump at 0
        assert 0 <= x[0, 1] < 2 * math.pi
    elif encoding == "wrapped":
        assert x[0, 1] == pytest.approx(-0.1, abs=1e-6)
    else:
        assert x[0, 1:4] == pytest.approx([math.cos(-0.1), math.sin(-0.1), 0.2], abs=1e-6)
    with pytest.raises(ValueError, match="unknown belief encoding"):
        encode(np.array([0.0]), mean, var, "bogus")
