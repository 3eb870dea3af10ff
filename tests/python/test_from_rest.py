"""from_rest:S:SPEC (the reference library's trajectories): SPEC faded in from rest at phi = 0
by the septic s(x) = 35 x^4 - 84 x^5 + 70 x^6 - 20 x^7, x = t / S. Expected values by hand:
s(1/2) = 1/2 and s'(1/2) = 35/16 (the polynomial at x = 1/2), s and its first three
derivatives 0 at x = 0, s = 1 beyond x = 1; and each derivative against central differences of
the one below (the product rule is the code's, the differences are not)."""

from __future__ import annotations

import numpy as np
import pytest

from pm3r_hil.model.reference import Reference, ReferenceModelError

FADE = 0.25


def _arr(sp: object) -> list[np.ndarray]:
    return [np.asarray(getattr(sp, f)) for f in ("phi", "dphi", "ddphi", "dddphi")]


@pytest.mark.parametrize("inner", ["coning", "random_sines"])
def test_starts_at_rest_and_is_the_trajectory_after_the_fade(ref: Reference, inner: str) -> None:
    with ref.trajectory(f"from_rest:{FADE}:{inner}") as f, ref.trajectory(inner) as g:
        assert f.duration == g.duration
        for a in _arr(f.sample(0.0)):
            np.testing.assert_array_equal(a, 0.0)
        for t in (FADE, FADE + 0.1, 1.0):
            for a, b in zip(_arr(f.sample(t)), _arr(g.sample(t)), strict=True):
                np.testing.assert_allclose(a, b, rtol=1e-13, atol=1e-15)
        half, inner_half = _arr(f.sample(FADE / 2)), _arr(g.sample(FADE / 2))
        np.testing.assert_allclose(half[0], 0.5 * inner_half[0], rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(
            half[1], 35.0 / 16.0 / FADE * inner_half[0] + 0.5 * inner_half[1], rtol=1e-12
        )


def test_each_derivative_is_that_of_the_one_below(ref: Reference) -> None:
    h = 1e-6
    with ref.trajectory(f"from_rest:{FADE}:coning") as f:
        for t in (0.03, 0.1, 0.2):
            lo, mid, hi = _arr(f.sample(t - h)), _arr(f.sample(t)), _arr(f.sample(t + h))
            for n in range(3):
                # Central difference error h^2 / 6 times the next derivative (below 1e4 here).
                np.testing.assert_allclose((hi[n] - lo[n]) / (2 * h), mid[n + 1], atol=1e-6)


@pytest.mark.parametrize(
    "spec", ["from_rest:x:coning", "from_rest:0.25", "from_rest:0:coning", "from_rest:0.25:nope"]
)
def test_bad_specs_are_refused(ref: Reference, spec: str) -> None:
    with pytest.raises(ReferenceModelError):
        ref.trajectory(spec)
