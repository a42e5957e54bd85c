"""FAB-MAP location inference (Cummins & Newman 2008), with the Chow–Liu tree in the place model.

An observation is the binary vector ``z`` of words present in an image.  A place ``L`` is the
vector ``p(e_q = 1 | L)`` that each word truly exists there.  The detector model is
``p(z = 1 | e = 1) = p_obs`` and ``p(z = 1 | e = 0) = p_false``.

Observation likelihood under the Chow–Liu tree (``mode="chow_liu"``)::

    p(Z | L) = Π_q Σ_{e ∈ {0,1}} p(z_q | e_q = e, z_parent(q)) p(e_q = e | L)

with ``p(z_q | e, z_p) ∝ p(z_q | e) p(z_q | z_p) / p(z_q)`` normalised over ``z_q`` (the word's
own existence and its parent's observation are independent given ``z_q``).  openFABMAP's
generator drops the parent here (its issue #1); posekit keeps it.  ``mode="naive_bayes"``
uses ``p(z_q | e)`` alone, for comparison.

New place: the mean likelihood of the observation under places made from each training image
("sampled", as the design says), or the mean field ``p(e|new) = p(z)``.  The posterior over
{known places, new place} uses a uniform prior (or a motion prior favouring the neighbours of
the last match).  Places among the last ``exclude_recent`` images are not candidates: the
camera is still there, which is not a loop closure.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.special import logsumexp

from posekit.errors import ConfigError
from posekit.places.chow_liu import ChowLiuTree

__all__ = ["FabMap", "FabMapConfig"]


@dataclass(frozen=True)
class FabMapConfig:
    """Settings of FAB-MAP: the observation model and the place prior."""

    mode: str = "chow_liu"  # or "naive_bayes"
    p_obs: float = 0.39  # p(z = 1 | e = 1)
    p_false: float = 0.005  # p(z = 1 | e = 0)
    new_place: str = "sampled"  # or "mean_field"
    new_place_prior: float | None = None  # None: uniform over known places and the new one
    exclude_recent: int = 10
    motion_prior: bool = False
    smoothing: float = 0.99  # p <- s p + (1 - s) / (n + 1), as openFABMAP


class FabMap:
    """Incremental FAB-MAP: :meth:`add` an observation, get its posterior over places."""

    def __init__(self, tree: ChowLiuTree, training: NDArray[np.bool_], config: FabMapConfig | None = None):
        self.cfg = config or FabMapConfig()
        if self.cfg.mode not in ("chow_liu", "naive_bayes"):
            raise ConfigError(f"unknown FAB-MAP mode '{self.cfg.mode}' (chow_liu or naive_bayes)")
        if self.cfg.new_place not in ("sampled", "mean_field"):
            raise ConfigError(f"unknown new-place model '{self.cfg.new_place}' (sampled or mean_field)")
        self.tree = tree
        self._places = np.empty((64, tree.size))
        self._count = 0
        self._training_places = np.stack([self.place_from(z) for z in np.asarray(training, dtype=bool)])
        self._last_match: int | None = None

    @property
    def size(self) -> int:
        return self.tree.size

    @property
    def places(self) -> NDArray[np.float64]:
        """``p(e = 1 | L)`` of every known place, ``(n, V)`` (a view)."""
        return self._places[: self._count]

    def add_place(self, z: NDArray[np.bool_]) -> None:
        """Store an observation as a new place without inference."""
        if self._count == len(self._places):
            grown = np.empty((2 * len(self._places), self.tree.size))
            grown[: self._count] = self._places[: self._count]
            self._places = grown
        self._places[self._count] = self.place_from(z)
        self._count += 1

    def forget_last(self) -> None:
        """Drop the most recently added place."""
        self._count = max(0, self._count - 1)

    def place_from(self, z: NDArray[np.bool_]) -> NDArray[np.float64]:
        """``p(e = 1 | z)`` of a place seen once, with the marginal ``p(z)`` as prior on ``e``."""
        c = self.cfg
        prior = self.tree.p_z
        like1 = np.where(z, c.p_obs, 1.0 - c.p_obs)
        like0 = np.where(z, c.p_false, 1.0 - c.p_false)
        return like1 * prior / (like1 * prior + like0 * (1.0 - prior))

    def _word_terms(self, z: NDArray[np.bool_]) -> tuple[NDArray, NDArray]:
        """``p(z_q | e_q = 1, ·)`` and ``p(z_q | e_q = 0, ·)`` for the observed ``z`` (V,) each."""
        c = self.cfg
        det1 = np.where(z, c.p_obs, 1.0 - c.p_obs)  # p(z_q | e=1)
        det0 = np.where(z, c.p_false, 1.0 - c.p_false)
        if c.mode == "naive_bayes":
            return det1, det0
        t = self.tree
        zp = z[t.parent]
        p1_given_parent = t.p_z_given_parent[np.arange(t.size), zp.astype(int)]
        pz_par = np.where(z, p1_given_parent, 1.0 - p1_given_parent)  # p(z_q | z_p)
        pz_par_other = 1.0 - pz_par
        marg = np.where(z, t.p_z, 1.0 - t.p_z)
        marg_other = 1.0 - marg
        out = []
        for det in (det1, det0):
            num = det * pz_par / marg
            den = num + (1.0 - det) * pz_par_other / marg_other
            out.append(num / den)
        root = t.root  # the root has no parent: p(z_r | e)
        out[0][root], out[1][root] = det1[root], det0[root]
        return out[0], out[1]

    def log_likelihoods(self, z: NDArray[np.bool_], places: NDArray[np.float64]) -> NDArray[np.float64]:
        """``log p(Z | L)`` for each place row of ``places`` ``(P, V)``."""
        a1, a0 = self._word_terms(np.asarray(z, dtype=bool))
        return np.log(a0 + (a1 - a0) * places).sum(axis=1)

    def new_place_log_likelihood(self, z: NDArray[np.bool_]) -> float:
        if self.cfg.new_place == "mean_field":
            return float(self.log_likelihoods(z, self.tree.p_z[None, :])[0])
        ll = self.log_likelihoods(z, self._training_places)
        return float(logsumexp(ll) - np.log(len(ll)))

    def add(self, z: NDArray[np.bool_]) -> tuple[NDArray[np.float64], float]:
        """Posterior over the known places (``(n,)``, 0 for excluded recent ones) and the new place.

        The observation then becomes a new place.
        """
        c = self.cfg
        z = np.asarray(z, dtype=bool)
        n = self._count
        candidates = max(0, n - c.exclude_recent)
        post = np.zeros(n)
        ll_new = self.new_place_log_likelihood(z)
        if candidates > 0:
            ll = self.log_likelihoods(z, self._places[:candidates])
            if c.new_place_prior is None:
                log_prior = np.full(candidates + 1, -np.log(candidates + 1))
            else:
                log_prior = np.r_[np.full(candidates, np.log((1 - c.new_place_prior) / candidates)),
                                  np.log(c.new_place_prior)]
            if c.motion_prior and self._last_match is not None and self._last_match < candidates:
                boost = np.zeros(candidates + 1)
                lo, hi = max(self._last_match - 1, 0), min(self._last_match + 2, candidates)
                boost[lo:hi] = np.log(3.0)
                log_prior = log_prior + boost
                log_prior -= logsumexp(log_prior)
            joint = np.r_[ll, ll_new] + log_prior
            p = np.exp(joint - logsumexp(joint))
            p = c.smoothing * p + (1.0 - c.smoothing) / (candidates + 1)
            post[:candidates] = p[:candidates]
            p_new = float(p[-1])
            best = int(np.argmax(post[:candidates]))
            self._last_match = best if post[best] > p_new else None
        else:
            p_new = 1.0
        self.add_place(z)
        return post, p_new
