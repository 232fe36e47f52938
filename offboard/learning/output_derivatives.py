"""y^(r) of the slung-load system estimated from its output y = (p, psi) alone.

What a real vehicle can do where b_p, A_p of (4.27) are unknown (thesis §4.2, "numerical
derivation techniques ... from the plant output"). The output is sampled at the physics rate,
h apart, after every RK4 substep. With the input vbar held over each control period, y^(6) of a
position is b + A vbar there: it jumps from one period to the next, and y^(5) is the highest
continuous derivative.

- Positions: the least-squares polynomial of degree 6 through the ``n = W s + 1`` samples of the
  last W control periods (s substeps each; Savitzky–Golay weights), whose 6th derivative is one
  number for the window, ``y^(6)_hat = sum_i w_i y_i``. Where y^(6) is a constant c_j on period
  j the estimate is ``sum_j K_j c_j`` with ``K_j = sum_i w_i phi_j(t_i)``, phi_j the output a
  unit y^(6) on period j alone leaves, ``((t - a_j)_+^6 - (t - b_j)_+^6) / 6!``; sum_j K_j = 1
  (the fit is exact for a polynomial of degree 6). The loss compares it with the same weighted
  mean of v_r, ``sum_j K_j v_r,j``: the estimate is of a window, not of one step.
- Yaw: the polynomial of degree 2 through the s + 1 samples of the last period (psi'' of this
  step's input alone; unwrapped from sample to sample).

Rounding sets the shortest window: one period of 4 ms moves a position by
``y^(6) (4 ms)^6 / 6! = 5.7e-18 m`` per m/s^6, below the rounding of a position of a few metres
(4.4e-16 m at 3 m), and the rounding noise of the estimate grows as T^-6 with the window's
length T (``docs/learning.md`` has the figures).
"""

from __future__ import annotations

import math

import numpy as np

#: Derivative orders of the outputs (p1, p2, p3, psi): the relative degree (4.21).
ORDERS = (6, 6, 6, 2)


def fit_weights(n: int, h: float, degree: int, order: int) -> np.ndarray:
    """Weights of a derivative of the least-squares polynomial through equally spaced samples.

    Parameters
    ----------
    n : int
        Samples, > degree.
    h : float
        Their spacing, s.
    degree : int
        Degree of the polynomial.
    order : int
        The derivative, <= degree, evaluated at the window's centre.

    Returns
    -------
    ndarray, shape (n,)
        w, with ``sum_i w_i y_i`` the derivative of the fit (units of y per s^order); oldest
        sample first.
    """
    half = (n - 1) * h / 2
    x = (np.arange(n) * h - half) / half  # on [-1, 1], for conditioning
    pinv = np.linalg.pinv(np.vander(x, degree + 1, increasing=True))
    return math.factorial(order) * pinv[order] / half ** order


def period_kernel(weights: np.ndarray, periods: int, substeps: int, h: float) -> np.ndarray:
    """The weight of each period's y^(6) in a 6th-derivative estimate (see the module's text).

    Parameters
    ----------
    weights : ndarray, shape (periods * substeps + 1,)
        :func:`fit_weights` of the 6th derivative, oldest sample first.
    periods, substeps : int
        W and s.
    h : float
        The sample spacing, s.

    Returns
    -------
    ndarray, shape (periods,)
        K_j, oldest period first; they sum to 1.
    """
    t = np.arange(periods * substeps + 1) * h
    edges = np.arange(periods + 1) * substeps * h
    ramp = [np.clip(t - e, 0.0, None) ** 6 / 720.0 for e in edges]
    return np.array([weights @ (ramp[j] - ramp[j + 1]) for j in range(periods)])


class OutputDerivatives:
    """Ring buffers of the output samples and of v_r, and the loss estimated from them.

    Parameters
    ----------
    num_envs : int
        N.
    periods : int
        W, control periods in the position channels' window (>= 2).
    substeps : int
        s, output samples per control period (the RK4 substeps).
    h : float
        The sample spacing (the substep), s.

    Attributes
    ----------
    w6 : ndarray, shape (W s + 1,)
        The 6th-derivative weights of the positions' window, oldest sample first (1/s^6).
    w2 : ndarray, shape (s + 1,)
        The 2nd-derivative weights of yaw's last period (1/s^2).
    kernel : ndarray, shape (W,)
        K_j, oldest period first.
    filled : ndarray of int, shape (N,)
        Whole periods recorded since each environment's restart.

    Raises
    ------
    ValueError
        For a window with fewer samples than the polynomial needs.
    """

    def __init__(self, num_envs: int, periods: int, substeps: int, h: float) -> None:
        if not (isinstance(periods, int) and periods * substeps + 1 > ORDERS[0]):
            raise ValueError(f"loss_window must be a whole number of control periods with more "
                             f"than {ORDERS[0]} output samples ({substeps} per period), got "
                             f"{periods!r}")
        n = periods * substeps + 1
        self.periods, self.substeps, self.n = periods, substeps, n
        self.w6 = fit_weights(n, h, ORDERS[0], ORDERS[0])
        self.w2 = fit_weights(substeps + 1, h, ORDERS[3], ORDERS[3])
        self.kernel = period_kernel(self.w6, periods, substeps, h)
        self._y = np.zeros((n, num_envs, 4))  # ring of samples, a slot a sample
        self._v_r = np.zeros((periods, num_envs, 4))  # ring of v_r, a slot a period
        self._slot = 0  # the newest sample
        self._period = 0  # the newest v_r
        self.filled = np.zeros(num_envs, dtype=np.int64)  # whole periods since the restart

    def restart(self, mask: np.ndarray, s: np.ndarray) -> None:
        """Start the histories of the environments of ``mask`` at plant states ``s``.

        Parameters
        ----------
        mask : ndarray of bool, shape (N,)
            Which.
        s : ndarray, shape (M, 23)
            Their plant states.
        """
        self._y[self._slot, mask, :3] = s[:, 0:3]
        self._y[self._slot, mask, 3] = _yaw(s)
        self.filled[mask] = 0

    def sample(self, s: np.ndarray) -> None:
        """Record the output after a substep.

        Parameters
        ----------
        s : ndarray, shape (N, 23)
            The plant states.
        """
        last, self._slot = self._slot, (self._slot + 1) % self.n
        new = self._y[self._slot]
        new[:, :3] = s[:, 0:3]
        prev = self._y[last, :, 3]
        new[:, 3] = prev + np.remainder(_yaw(s) - prev + math.pi, 2 * math.pi) - math.pi

    def applied(self, v_r: np.ndarray) -> None:
        """Record the v_r a control period is run with (before its substeps).

        Parameters
        ----------
        v_r : ndarray, shape (N, 4)
            m/s^6 (positions), rad/s^2 (yaw).
        """
        self._period = (self._period + 1) % self.periods
        self._v_r[self._period] = v_r

    def estimate(self) -> tuple[np.ndarray, np.ndarray]:
        """The estimated y^(r) and the v_r it compares with, after a period's substeps.

        Returns
        -------
        y_r : ndarray, shape (N, 4)
            y^(6) of the positions over the window, psi'' over the last period.
        v_r : ndarray, shape (N, 4)
            sum_j K_j v_r,j (positions), this period's v_r (yaw).
        """
        n, W, N = self.n, self.periods, self._y.shape[1]
        w6 = np.empty(n)  # the weights in the ring's order, oldest sample at slot + 1
        w6[(self._slot + 1 + np.arange(n)) % n] = self.w6
        kernel = np.empty(W)
        kernel[(self._period + 1 + np.arange(W)) % W] = self.kernel
        # einsum, not BLAS: OpenBLAS' threads on a (n, 4 N) product cost more than they save
        y_r = np.einsum("i,ij->j", w6, self._y.reshape(n, 4 * N)).reshape(N, 4)
        last = (self._slot - self.substeps + np.arange(self.substeps + 1)) % n
        y_r[:, 3] = np.einsum("i,ij->j", self.w2, self._y[last, :, 3])
        v_r = np.einsum("i,ij->j", kernel, self._v_r.reshape(W, 4 * N)).reshape(N, 4)
        v_r[:, 3] = self._v_r[self._period, :, 3]
        return y_r, v_r

    def loss(self) -> tuple[np.ndarray, np.ndarray]:
        """The estimated loss |v_r - y^(r)_hat|^2 after a period's substeps.

        Counts the period as filled first.

        Returns
        -------
        ell : ndarray, shape (N,)
            NaN where the window does not yet lie within the episode.
        valid : ndarray of bool, shape (N,)
            Where it does.
        """
        self.filled += 1
        y_r, v_r = self.estimate()
        ell = np.sum((v_r - y_r) ** 2, axis=1)
        valid = self.filled >= self.periods
        ell[~valid] = np.nan
        return ell, valid


def _yaw(s: np.ndarray) -> np.ndarray:
    """psi (rad) of the plant states' quaternions (w, x, y, z), (N,)."""
    w, x, y, z = s[:, 12], s[:, 13], s[:, 14], s[:, 15]
    return np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


__all__ = ["ORDERS", "OutputDerivatives", "fit_weights", "period_kernel"]
