import numpy as np
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from coddyac_batch.pca import eigenbasis, gram_chunk, gram_combine, gram_finalize, project, reconstruct, trajectories
from coddyac_batch.pca.gram import centered_energy

finite = st.floats(-100, 100, allow_nan=False, width=32)


@st.composite
def animations(draw):
    f = draw(st.integers(1, 6))
    v = draw(st.integers(1, 40))
    return draw(arrays(np.float32, (f, v, 3), elements=finite))


def test_trajectory_rows_are_frame_major_xyz():
    verts = np.arange(2 * 3 * 3, dtype=np.float32).reshape(2, 3, 3)
    x = trajectories(verts)
    assert x.shape == (6, 3)
    assert np.array_equal(x[:, 1], [3, 4, 5, 12, 13, 14])


@given(animations(), st.integers(1, 7), st.booleans())
def test_chunked_gram_equals_direct(verts, chunk, center):
    parts = [gram_chunk(verts[:, a:a + chunk]) for a in range(0, verts.shape[1], chunk)]
    gram, mean = gram_finalize(gram_combine(parts[::-1]), center=center)
    x = trajectories(verts)
    m = x.mean(axis=1) if center else np.zeros(x.shape[0])
    direct = (x - m[:, None]) @ (x - m[:, None]).T
    scale = max(1.0, np.abs(direct).max())
    assert np.allclose(gram, direct, atol=1e-9 * scale)
    assert np.allclose(mean, m)


@given(animations())
def test_centered_energy_is_kg_denominator(verts):
    centroid = verts.astype(np.float64).mean(axis=1, keepdims=True)
    expected = np.sum((verts - centroid) ** 2)
    got = centered_energy(gram_chunk(verts))
    assert np.isclose(got, expected, rtol=1e-6, atol=1e-6 * max(1.0, float(np.sum(verts.astype(np.float64) ** 2))))


@given(animations())
def test_discarded_eigenvalues_are_truncation_error(verts):
    gram, mean = gram_finalize(gram_chunk(verts), center=True)
    eig = eigenbasis(gram)
    n = max(1, len(eig.values) // 2)
    basis = eig.basis(n)
    coeffs = project(verts, basis, mean)
    approx = reconstruct(coeffs, basis, mean).astype(np.float64)
    err = np.sum((verts - approx) ** 2)
    energy = float(np.trace(gram))
    # reconstruct rounds to float32, hence the tolerance relative to the data's magnitude
    assert abs(err - eig.truncation_error(n)) <= 1e-5 * max(1.0, energy) + 1e-6 * np.sum(verts.astype(np.float64) ** 2)


def test_eigenbasis_is_sorted_orthonormal_and_sign_fixed():
    rng = np.random.default_rng(0)
    a = rng.normal(size=(12, 12))
    eig = eigenbasis(a @ a.T)
    assert np.all(np.diff(eig.values) <= 1e-12)
    assert np.allclose(eig.vectors.T @ eig.vectors, np.eye(12), atol=1e-10)
    pivots = eig.vectors[np.argmax(np.abs(eig.vectors), axis=0), np.arange(12)]
    assert np.all(pivots > 0)
    again = eigenbasis((a @ a.T).copy())
    assert np.array_equal(eig.vectors, again.vectors)


def test_projection_refits_to_a_rounded_basis():
    rng = np.random.default_rng(1)
    verts = rng.normal(size=(5, 50, 3)).astype(np.float32)
    gram, mean = gram_finalize(gram_chunk(verts), center=True)
    basis = eigenbasis(gram).basis(6).astype(np.float16).astype(np.float64)
    coeffs = project(verts, basis, mean)
    x = trajectories(verts) - mean[:, None]
    # Least squares: the residual is orthogonal to the rounded basis.
    resid = x - basis @ coeffs.T
    assert np.abs(basis.T @ resid).max() < 1e-8 * np.abs(x).max() * x.shape[1]
