"""Identify Appendix C ODE parameters from target telemetry: multiple shooting + Adam.

Windows of W control periods (default 25 = 1 s) start from the measured state; the JAX ODE
(ode_jax) replays the recorded controls from there, and the loss is the mean squared,
per-channel-scaled difference to the measured states over the window (multiple shooting:
every window restarts from data, so errors cannot compound past W steps). The fitted
parameters (FIT_PARAMS, reference/sysid.md gives the list and the reasons) live between
physical bounds through a sigmoid: theta = lo + (hi - lo) sigmoid(z), z optimised by
optax.adam. The iterate with the lowest loss on the validation windows (other tracks) is
kept; a fit whose validation loss does not improve enough is refused (FitNotConverged).
Uncertainty: the Gauss-Newton covariance 2 L / N_w H^-1 from jax.hessian of the training
loss at the optimum (N_w windows counted as independent samples; the loss is a Cauchy-
robustified mean square, so this is the usual M-estimator approximation).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax

from pia.dynamics import ode_jax
from pia.jax_x64 import x64
from pia.params import CarParams, Pacejka
from pia.sysid.telemetry import Episode


@dataclass(frozen=True)
class FitParam:
    """One identified parameter: CarParams field (tyre fields as 'tire_front.B'), bounds."""

    name: str
    lo: float
    hi: float
    unit: str


FIT_PARAMS = (
    FitParam("tire_front.B", 4.0, 30.0, "1/rad"),
    FitParam("tire_front.C", 0.8, 2.0, "-"),
    FitParam("tire_front.D", 0.8, 2.5, "-"),
    FitParam("tire_front.E", -2.0, 0.9, "-"),
    FitParam("tire_rear.B", 4.0, 30.0, "1/rad"),
    FitParam("tire_rear.C", 0.8, 2.0, "-"),
    FitParam("tire_rear.D", 0.8, 2.5, "-"),
    FitParam("tire_rear.E", -2.0, 0.9, "-"),
    FitParam("drag_coeff", 0.4, 2.0, "-"),
    FitParam("downforce_coeff", 1.0, 6.0, "-"),
    FitParam("front_downforce_split", 0.25, 0.6, "-"),
    FitParam("brake_front_n", 2000.0, 15000.0, "N"),
    FitParam("brake_rear_n", 1500.0, 12000.0, "N"),
    FitParam("torque_scale", 0.6, 1.4, "- (x Table 5 map)"),
    FitParam("long_capacity_rear", 0.6, 2.5, "-"),
)
"""Bounds: physically plausible for a slick-tyred F3 car (MF: C ~ 1-2, E < 1; C_D, C_L of
open-wheelers ~0.7-1.5 / 2-5), wide enough that none should bind at a sane optimum."""

CHANNEL_SCALE = np.array([0.5, 0.5, 0.02, 0.5, 0.2, 0.05])
"""Residual scales of [X_m, Y_m, psi_rad, vx_mps, vy_mps, r_radps]: each channel counts as
one unit at 0.5 m, 0.02 rad, 0.5 m/s, 0.2 m/s, 0.05 rad/s (errors a racing engineer would
call equally bad after 1 s)."""


@dataclass(frozen=True)
class FitConfig:
    """Multiple-shooting fit settings."""

    window_steps: int = 100
    """Shooting window, control periods (100 = 4 s: the best 5 s validation replay error of
    reference/sysid_sweep.md; longer windows would exceed the telemetry's shortest,
    crash-ended episodes)."""
    stride_steps: int = 50
    """Window start spacing, control periods."""
    min_speed_mps: float = 5.0
    """Windows whose measured speed drops below this are left out (low-speed blend region)."""
    steps: int = 600
    """Adam iterations (the best iterate of the chosen fit was 225)."""
    batch_windows: int = 64
    """Windows per Adam step (seeded random draw)."""
    learning_rate: float = 0.03
    """Adam step size in the sigmoid-reparameterised space."""
    eval_every: int = 25
    """Full train/validation loss every this many iterations (history, best iterate)."""
    min_val_improvement: float = 0.05
    """Refuse the fit unless the validation loss falls by at least this fraction."""
    seed: int = 0
    """Seed of the minibatch draws."""


class Windows(NamedTuple):
    """B shooting windows: start states (B, 6), controls (W, B, 4), measured states (W, B, 6),
    grip (B,)."""

    x0: np.ndarray
    u: np.ndarray
    target: np.ndarray
    grip: np.ndarray

    def take(self, idx: np.ndarray) -> Windows:
        return Windows(self.x0[idx], self.u[:, idx], self.target[:, idx], self.grip[idx])

    @property
    def count(self) -> int:
        return self.x0.shape[0]


def make_windows(episodes: list[Episode], cfg: FitConfig) -> Windows:
    """All windows of `window_steps` periods every `stride_steps` above `min_speed_mps`."""
    W, x0, u, tgt, g = cfg.window_steps, [], [], [], []
    for e in episodes:
        speed = np.hypot(e.states[:, 3], e.states[:, 4])
        for s in range(0, e.controls.shape[0] - W + 1, cfg.stride_steps):
            if speed[s : s + W + 1].min() < cfg.min_speed_mps:
                continue
            x0.append(e.states[s])
            u.append(e.controls[s : s + W])
            tgt.append(e.states[s + 1 : s + W + 1])
            g.append(e.grip[s])
    if not x0:
        raise ValueError(f"no {W}-step window above {cfg.min_speed_mps} m/s in the telemetry")
    return Windows(np.stack(x0), np.stack(u, 1), np.stack(tgt, 1), np.asarray(g))


# --- parameters ------------------------------------------------------------------------------

LO = np.array([p.lo for p in FIT_PARAMS])
HI = np.array([p.hi for p in FIT_PARAMS])


def nominal_theta(car: CarParams) -> np.ndarray:
    """(P,) the FIT_PARAMS values of `car` (torque_scale 1 = the car's own map)."""
    out = []
    for p in FIT_PARAMS:
        if p.name == "torque_scale":
            out.append(1.0)
        elif "." in p.name:
            tyre, coef = p.name.split(".")
            out.append(getattr(getattr(car, tyre), coef))
        else:
            out.append(getattr(car, p.name))
    return np.asarray(out, dtype=np.float64)


def theta_of_z(z):
    """Bounded physical parameters from unconstrained z (sigmoid between LO and HI)."""
    return LO + (HI - LO) * jax.nn.sigmoid(z)


def z_of_theta(theta: np.ndarray) -> np.ndarray:
    f = np.clip((theta - LO) / (HI - LO), 1e-6, 1 - 1e-6)
    return np.log(f / (1.0 - f))


def apply_theta(base: ode_jax.OdeParams, theta) -> ode_jax.OdeParams:
    """OdeParams with the FIT_PARAMS replaced by theta (traceable: JAX arrays allowed)."""
    v = {p.name: theta[i] for i, p in enumerate(FIT_PARAMS)}
    tf = jnp.asarray(base.tire_front)
    tr = jnp.asarray(base.tire_rear)
    for i, coef in enumerate("BCDE"):
        tf = tf.at[i].set(v[f"tire_front.{coef}"])
        tr = tr.at[i].set(v[f"tire_rear.{coef}"])
    return base._replace(
        tire_front=tf, tire_rear=tr, drag_coeff=v["drag_coeff"],
        downforce_coeff=v["downforce_coeff"], front_downforce_split=v["front_downforce_split"],
        brake_front_n=v["brake_front_n"], brake_rear_n=v["brake_rear_n"],
        torque_nm=jnp.asarray(base.torque_nm) * v["torque_scale"],
        long_capacity_rear=v["long_capacity_rear"],
    )  # fmt: skip


def car_of_theta(base: CarParams, theta: np.ndarray) -> CarParams:
    """The CarParams that `dynamics="ode"` (OdeDynamics(params=...)) runs with theta."""
    v = {p.name: float(t) for p, t in zip(FIT_PARAMS, theta, strict=True)}
    tyres = {}
    for tyre in ("tire_front", "tire_rear"):
        t = getattr(base, tyre)
        tyres[tyre] = Pacejka(*(v[f"{tyre}.{c}"] for c in "BCDE"), t.Sh, t.Sv)
    scale = v["torque_scale"]
    return dataclasses.replace(
        base, **tyres, drag_coeff=v["drag_coeff"], downforce_coeff=v["downforce_coeff"],
        front_downforce_split=v["front_downforce_split"], brake_front_n=v["brake_front_n"],
        brake_rear_n=v["brake_rear_n"],
        torque_map_nm=tuple(float(t) * scale for t in base.torque_map_nm),
        long_capacity_rear=v["long_capacity_rear"],
    )  # fmt: skip


# --- loss ------------------------------------------------------------------------------------


ROBUST_SCALE = 1.0
"""Per-window mean-square error (in CHANNEL_SCALE units) beyond which a window counts
logarithmically (Cauchy loss c log(1 + e / c)). On the nominal ODE, 1 % of the windows
(spins, where 1 s of divergence is chaos rather than parameters) held 90 % of the plain
mean-square loss and steered the fit; below c the loss is the mean square."""


def window_loss(base: ode_jax.OdeParams, theta, w: Windows, mask) -> jax.Array:
    """Mean over the windows with mask (B,) 1 of the Cauchy-robustified per-window mean of
    ((ODE - measured) / CHANNEL_SCALE)^2 over steps and channels (mask 0 rows only pad a
    batch to the compiled shape)."""
    p = apply_theta(base, theta)
    xs = ode_jax._rollout(p, w.x0, w.u, w.grip)[1:]  # (W, B, 6)
    d = xs - w.target
    d = d.at[..., 2].set(jnp.arctan2(jnp.sin(d[..., 2]), jnp.cos(d[..., 2])))  # wrap yaw
    per_window = jnp.mean((d / CHANNEL_SCALE) ** 2, axis=(0, 2))  # (B,)
    robust = ROBUST_SCALE * jnp.log1p(per_window / ROBUST_SCALE)
    return jnp.sum(mask * robust) / jnp.sum(mask)


class FitNotConverged(RuntimeError):
    """The optimiser did not reach a usable optimum; nothing is written."""


@dataclass
class FitResult:
    theta: np.ndarray  # (P,) identified values
    theta0: np.ndarray  # (P,) nominal values
    std: np.ndarray  # (P,) standard errors from the Hessian (NaN: not identifiable here)
    corr: np.ndarray  # (P, P) correlation matrix of the estimate
    history: list[tuple[int, float, float]]  # (iteration, train loss, validation loss)
    train_windows: int
    val_windows: int
    best_iteration: int


class Objective:
    """The loss and its gradient in theta, jitted once for one batch shape (compiling the
    RK4 scan and its adjoint takes ~1 min on a busy 2-core CPU; a batch runs in ~0.1 s), so
    every evaluation (Adam steps, full losses, the Hessian) pads its windows to that shape."""

    def __init__(self, base: CarParams, batch: int):
        self.p0, self.batch = ode_jax.from_car(base), batch
        self._vg = jax.jit(jax.value_and_grad(lambda th, w, m: window_loss(self.p0, th, w, m)))

    def chunks(self, w: Windows):
        for i in range(0, w.count, self.batch):
            idx = np.arange(i, i + self.batch)
            mask = (idx < w.count).astype(np.float64)
            yield w.take(np.minimum(idx, w.count - 1)), mask

    def value_and_grad(self, theta, w: Windows) -> tuple[float, np.ndarray]:
        """Loss and gradient over all windows of w (chunk means weighted by window count)."""
        tot, grad = 0.0, np.zeros(len(FIT_PARAMS))
        for part, mask in self.chunks(w):
            v, g = self._vg(jnp.asarray(theta), part, mask)
            tot += float(v) * mask.sum()
            grad += np.asarray(g) * mask.sum()
        return tot / w.count, grad / w.count


def fit(base: CarParams, train: Windows, val: Windows, cfg: FitConfig, log=print) -> FitResult:
    """Adam on z = logit(theta) from the nominal car; returns the best-on-validation iterate
    with its Hessian uncertainty. Raises FitNotConverged (non-finite loss, or validation loss
    not improved by cfg.min_val_improvement)."""
    with x64():
        return _fit(base, train, val, cfg, log)


def _fit(base: CarParams, train: Windows, val: Windows, cfg: FitConfig, log) -> FitResult:
    obj = Objective(base, cfg.batch_windows)
    theta0 = nominal_theta(base)
    opt = optax.adam(cfg.learning_rate)
    z = jnp.asarray(z_of_theta(theta0))
    state = opt.init(z)
    rng = np.random.default_rng(cfg.seed)
    history: list[tuple[int, float, float]] = []
    best = (np.inf, theta0, 0)
    for it in range(cfg.steps + 1):
        theta = np.asarray(theta_of_z(z))
        if it % cfg.eval_every == 0 or it == cfg.steps:
            tl, vl = obj.value_and_grad(theta, train)[0], obj.value_and_grad(theta, val)[0]
            history.append((it, tl, vl))
            log(f"sysid fit: iter {it:4d}  train {tl:.4g}  val {vl:.4g}")
            if not (np.isfinite(tl) and np.isfinite(vl)):
                raise FitNotConverged(f"loss is not finite at iteration {it}")
            if vl < best[0]:
                best = (vl, theta, it)
        if it == cfg.steps:
            break
        idx = rng.choice(train.count, size=min(cfg.batch_windows, train.count), replace=False)
        _, g_theta = obj.value_and_grad(theta, train.take(idx))
        sig = (theta - LO) / (HI - LO)
        g_z = g_theta * (HI - LO) * sig * (1.0 - sig)  # d theta / d z of the sigmoid
        upd, state = opt.update(jnp.asarray(g_z), state, z)
        z = optax.apply_updates(z, upd)
    val0, val_best = history[0][2], best[0]
    if not val_best <= (1.0 - cfg.min_val_improvement) * val0:
        raise FitNotConverged(
            f"validation loss {val_best:.4g} is not {100 * cfg.min_val_improvement:.0f} % below "
            f"the nominal {val0:.4g} after {cfg.steps} iterations"
        )
    theta = best[1]
    H, L = hessian(obj, theta, train)
    std, corr = uncertainty(H, L, train.count)
    return FitResult(theta, theta0, std, corr, history, train.count, val.count, best[2])


def hessian(obj: Objective, theta: np.ndarray, w: Windows) -> tuple[np.ndarray, float]:
    """(P, P) Hessian of the training loss at theta and the loss there. Central differences
    of the exact (autodiff) gradient, step 1e-4 of each parameter's range: it reuses the one
    compiled gradient (jax.hessian would compile a second, ~3x larger program: ~3 min here);
    tests/test_sysid_fit.py checks it against jax.hessian on a small problem."""
    P = theta.size
    H = np.zeros((P, P))
    for j in range(P):
        h = 1e-4 * (HI[j] - LO[j])
        e = np.zeros(P)
        e[j] = h
        H[:, j] = (obj.value_and_grad(theta + e, w)[1] - obj.value_and_grad(theta - e, w)[1]) / (
            2 * h
        )
    return 0.5 * (H + H.T), obj.value_and_grad(theta, w)[0]


def uncertainty(H: np.ndarray, loss: float, n_windows: int) -> tuple[np.ndarray, np.ndarray]:
    """Standard errors (P,) and correlations (P, P): cov = 2 L / N_w H^-1 (Gauss-Newton for a
    mean-square loss; the N_w windows count as independent samples, so residuals within a
    window, which are correlated, are not over-counted). Eigen-directions with eigenvalue
    <= 1e-8 of the largest are unidentified: parameters loading on them get NaN."""
    lam, V = np.linalg.eigh(H)
    ok = lam > 1e-8 * lam.max()
    cov = (V[:, ok] / lam[ok]) @ V[:, ok].T * (2.0 * loss / n_windows)
    weak = (np.abs(V[:, ~ok]) > 0.3).any(axis=1)
    std = np.sqrt(np.maximum(np.diag(cov), 0.0))
    std[weak] = np.nan
    d = np.where(std > 0, std, np.nan)
    return std, cov / np.outer(d, d)
