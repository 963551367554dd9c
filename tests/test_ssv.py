"""Mixed real/complex mu bounds (analysis.ssv): known values, ordering on random problems, certificates, errors."""

import numpy as np
import pytest
from paper_loops import paper_problem, response
from quadhinf import paper
from quadhinf.analysis import mu, ssv

RNG = np.random.default_rng(19)


def _random(n_freq, n):
    return RNG.normal(size=(n_freq, n, n)) + 1j * RNG.normal(size=(n_freq, n, n))


def _sigma_max(m):
    return np.linalg.svd(m, compute_uv=False)[:, 0]


def test_real_scalar_on_real_and_complex_numbers():
    up, lo = ssv(np.array([[[-0.7]]]), [("real", 1)])
    np.testing.assert_allclose([up[0], lo[0]], [0.7, 0.7], rtol=1e-10)
    # No real delta makes 1 - m delta vanish for a non-real m: mu = 0 (and the complex mu would be |m| = 0.5).
    up, lo = ssv(np.array([[[0.3 + 0.4j]]]), [("real", 1)])
    assert up[0] < 1e-6 and lo[0] == 0.0
    up, lo = ssv(np.array([[[0.3 + 0.4j]]]), [("complex", 1)])
    np.testing.assert_allclose([up[0], lo[0]], [0.5, 0.5], rtol=1e-10)


def test_diagonal_real_matrices():
    d = np.array([[0.5, -2.0, 1.5], [0.1, 0.2, -0.3], [4.0, 0.0, 1.0]])
    m = np.stack([np.diag(row) for row in d]).astype(complex)
    up, lo = ssv(m, [("real", 1)] * 3)
    want = np.max(np.abs(d), axis=1)
    np.testing.assert_allclose(up, want, rtol=1e-8)
    np.testing.assert_allclose(lo, want, rtol=1e-8)


def test_full_complex_block_is_sigma_max():
    m = _random(20, 3)
    up, lo = ssv(m, [("complex", 3)])
    np.testing.assert_allclose(up, _sigma_max(m), rtol=1e-10)
    np.testing.assert_allclose(lo, _sigma_max(m), rtol=1e-8)


def test_complex_structure_equals_the_loop_bounds():
    # The RP structure of analysis.mu (1x1 uncertainty, 1x2 performance) posed on M padded to 3x3.
    G, W, K, Ws = paper_problem("pitch")
    om = np.logspace(-2, 4, 300)
    r = mu(G, W, K, Ws=Ws, Wu=paper.WU, omega=om, refine_peaks=False)
    fr = {k: response(v, om) for k, v in (("g", G), ("k", K), ("w", W), ("ws", Ws))}
    S = 1.0 / (1.0 + fr["g"] * fr["k"])
    col = np.stack([fr["w"] * fr["g"] * fr["k"] * S, fr["ws"] * S, paper.WU * fr["k"] * S], axis=1)
    m = np.zeros((om.size, 3, 3), complex)
    m[:, :, 0], m[:, :, 1] = -col, col
    up, lo = ssv(m, [("complex", 1), ("complex", 2)])
    np.testing.assert_allclose(up, r["robust_performance"], rtol=1e-7)
    np.testing.assert_allclose(lo, r["robust_performance_lower"], rtol=1e-7)


@pytest.mark.parametrize(("blocks", "share_within_10pct"), [
    ([("real", 1), ("complex", 1), ("complex", 2)], 0.95),
    # Repeated real scalars are the hardest for the power iteration (measured: 93 % of the problems within 10 %).
    ([("real", 2), ("complex", 2)], 0.85),
    ([("real", 1), ("repeated_complex", 2), ("complex", 1)], 0.95),
])
def test_random_mixed_problems_are_bracketed(blocks, share_within_10pct):
    n = sum(k for _, k in blocks)
    m = _random(60, n)
    res = ssv(m, blocks, full_output=True)
    assert np.all(res.lower <= res.upper * (1 + 1e-9))
    assert np.all(res.upper <= _sigma_max(m) * (1 + 1e-12))
    # A real block can only lower mu below the all-complex value.
    allc = [(("repeated_complex" if k > 1 else "complex") if kind == "real" else kind, k) for kind, k in blocks]
    up_c, _ = ssv(m, allc)
    assert np.all(res.upper <= up_c * (1 + 1e-6))
    gap = res.gap
    print(f"{blocks}: gap median {np.median(gap):.2e}, max {gap.max():.3f}")
    assert np.median(gap) < 0.01 and gap.max() < 0.25
    assert np.mean(gap <= 0.10) >= share_within_10pct


def test_perturbation_certifies_the_lower_bound():
    blocks = [("real", 1), ("complex", 1), ("complex", 2)]
    m = _random(30, 4)
    res = ssv(m, blocks, full_output=True)
    for k in range(m.shape[0]):
        d = res.perturbation[k]
        assert np.linalg.norm(d, 2) * res.lower[k] == pytest.approx(1.0, rel=1e-8)
        assert np.linalg.svd(np.eye(4) - m[k] @ d, compute_uv=False)[-1] < 1e-8
        assert abs(d[0, 0].imag) < 1e-10 * (1 + abs(d[0, 0]))
        off = d.copy()
        off[0, 0] = off[1, 1] = 0.0
        off[2:, 2:] = 0.0
        assert np.all(np.abs(off) < 1e-12)
        # D > 0 and the LMI of the upper bound holds at the reported value.
        D, Gs = res.d[k], res.g[k]
        lmi = m[k].conj().T @ D @ m[k] + 1j * (Gs @ m[k] - m[k].conj().T @ Gs) - res.upper[k] ** 2 * D
        assert np.max(np.linalg.eigvalsh(lmi)) <= 1e-9 * np.linalg.norm(D, 2) * res.upper[k] ** 2


def test_mixed_loop_with_zero_spread_is_the_complex_loop():
    G, W, K, Ws = paper_problem("roll")
    om = np.logspace(-1, 3, 120)
    c = mu(G, W, K, Ws=Ws, Wu=paper.WU, omega=om, refine_peaks=False)
    m = mu(G, W, K, Ws=Ws, Wu=paper.WU, omega=om, refine_peaks=False, real_gain=(1.0, 1.0))
    np.testing.assert_allclose(m["robust_stability"], c["robust_stability"], rtol=1e-7)
    np.testing.assert_allclose(m["robust_performance"], c["robust_performance"], rtol=1e-4)


def test_bad_input():
    m = _random(2, 3)
    with pytest.raises(ValueError, match="blocks add up to 2x2"):
        ssv(m, [("complex", 2)])
    with pytest.raises(ValueError, match=r"blocks\[1\]: kind"):
        ssv(m, [("real", 1), ("lti", 2)])
    with pytest.raises(ValueError, match=r"blocks\[0\]: size"):
        ssv(m, [("real", 0), ("complex", 3)])
    with pytest.raises(ValueError, match=r"blocks\[0\]: size"):
        ssv(m, [("real", True), ("complex", 2)])
    with pytest.raises(ValueError, match=r"blocks\[0\] must be"):
        ssv(m, ["real", ("complex", 2)])
    with pytest.raises(ValueError, match="at least one"):
        ssv(m, [])
    with pytest.raises(TypeError, match="blocks must be"):
        ssv(m, "complex")
    with pytest.raises(ValueError, match=r"shape \(n_freq, n, n\)"):
        ssv(np.zeros((2, 3, 2)), [("complex", 3)])
    with pytest.raises(ValueError, match=r"shape \(n_freq, n, n\)"):
        ssv(np.zeros(3), [("complex", 3)])
    bad = m.copy()
    bad[1, 0, 0] = np.nan
    with pytest.raises(ValueError, match="frequency index 1"):
        ssv(bad, [("complex", 3)])
    with pytest.raises(TypeError, match="numeric"):
        ssv(np.array([[["a"]]]), [("complex", 1)])
    # A single matrix is one frequency.
    up, lo = ssv(m[0], [("complex", 3)])
    assert up.shape == lo.shape == (1,)
