"""Accelerometer calibration fits on static poses, and how well the poses determine them.

Frosio et al. (2009), the thesis' eq. 2-3: calibrated ``a = S (v - O)`` with S symmetric
3x3 and O an offset, 9 unknowns, found by minimising ``sum_k (|S (v_k - O)|^2 - g^2)^2``
over at least nine static orientations. The six-parameter fit keeps S diagonal (offset +
scale per axis) for sessions with only the six axis poses. Inputs are per-pose mean
readings in g; g is 1 (the calibrated unit is g).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

FROSIO9 = "frosio9"
AXIS6 = "axis6"
N_PARAMS = {FROSIO9: 9, AXIS6: 6}

# Order of the off-diagonal elements of S in the parameter vector.
_OFF_DIAGONAL = ((0, 1), (0, 2), (1, 2))


@dataclass(frozen=True)
class FitResult:
    """A fitted accelerometer model and its diagnostics (all residuals over pose means)."""

    model: str  # FROSIO9 or AXIS6
    offset_g: np.ndarray  # O, (3,)
    scale: np.ndarray  # S, (3, 3), symmetric
    residual_before_mg: float  # RMS of |v| - 1 g over the poses, uncalibrated
    residual_after_mg: float  # RMS of |S (v - O)| - 1 g over the poses
    poses: int
    condition_number: float  # of the pose geometry for this model (inf: undetermined)
    converged: bool

    @property
    def positive_definite(self) -> bool:
        return bool(np.all(np.linalg.eigvalsh(self.scale) > 0))


def _unpack(params: np.ndarray, model: str) -> tuple[np.ndarray, np.ndarray]:
    offset_g = params[:3]
    scale = np.diag(params[3:6])
    if model == FROSIO9:
        for value, (i, j) in zip(params[6:9], _OFF_DIAGONAL):
            scale[i, j] = scale[j, i] = value
    return offset_g, scale


def _pack(offset_g: np.ndarray, scale: np.ndarray, model: str) -> np.ndarray:
    parts = [offset_g, np.diag(scale)]
    if model == FROSIO9:
        parts.append(np.array([scale[i, j] for i, j in _OFF_DIAGONAL]))
    return np.concatenate(parts).astype(float)


def _residuals(params: np.ndarray, v_g: np.ndarray, model: str) -> np.ndarray:
    offset_g, scale = _unpack(params, model)
    a = (v_g - offset_g) @ scale.T
    return np.einsum("ij,ij->i", a, a) - 1.0


def _jacobian(params: np.ndarray, v_g: np.ndarray, model: str) -> np.ndarray:
    """d r_k / d params with r_k = |S u_k|^2 - 1, u_k = v_k - O (S symmetric)."""
    offset_g, scale = _unpack(params, model)
    u = v_g - offset_g
    a = u @ scale.T
    columns = [-2.0 * (a @ scale)]  # dr/dO = -2 S^T a
    columns.append(2.0 * a * u)  # diagonal of S
    if model == FROSIO9:
        columns.append(np.column_stack([2.0 * (a[:, i] * u[:, j] + a[:, j] * u[:, i])
                                        for i, j in _OFF_DIAGONAL]))
    return np.hstack(columns)


def _ellipsoid_start(v_g: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """Closed-form start: the quadric through the readings, (v-O)^T Q (v-O) = 1, S = sqrt(Q).

    Solved as a homogeneous linear problem in (Q, linear term, constant); None when the
    poses do not determine it or it is not an ellipsoid.
    """
    x, y, z = v_g.T
    design = np.column_stack([x * x, y * y, z * z, 2 * x * y, 2 * x * z, 2 * y * z,
                              x, y, z, np.ones_like(x)])
    if v_g.shape[0] < 9 or np.linalg.matrix_rank(design) < 9:
        return None
    coeffs = np.linalg.svd(design)[2][-1]
    q = np.array([[coeffs[0], coeffs[3], coeffs[4]],
                  [coeffs[3], coeffs[1], coeffs[5]],
                  [coeffs[4], coeffs[5], coeffs[2]]])
    if np.trace(q) < 0:
        q, coeffs = -q, -coeffs
    try:
        offset_g = -0.5 * np.linalg.solve(q, coeffs[6:9])
    except np.linalg.LinAlgError:
        return None
    k = offset_g @ q @ offset_g - coeffs[9]
    eig, vec = np.linalg.eigh(q / k) if k > 0 else (np.array([-1.0]), None)
    if np.any(eig <= 0) or not np.all(np.isfinite(eig)):
        return None
    return offset_g, (vec * np.sqrt(eig)) @ vec.T


def geometry_condition_number(directions: np.ndarray, *, model: str = FROSIO9) -> float:
    """How well a set of pose directions determines the model: the condition number of the
    linearised problem at S = I, O = 0 (columns scaled to unit norm). inf when the poses
    leave some parameter undetermined (fewer poses than unknowns, or, e.g., only the six
    axis poses for the cross-axis terms). About 2-5 for well-spread poses.
    """
    d = np.asarray(directions, float)
    d = d / np.linalg.norm(d, axis=1, keepdims=True)
    n_params = N_PARAMS[model]
    if d.shape[0] < n_params:
        return float("inf")
    jac = _jacobian(_pack(np.zeros(3), np.eye(3), model), d, model)
    norms = np.linalg.norm(jac, axis=0)
    if np.any(norms < 1e-9):
        return float("inf")
    singular = np.linalg.svd(jac / norms, compute_uv=False)
    if singular[-1] < 1e-9 * singular[0]:
        return float("inf")
    return float(singular[0] / singular[-1])


def parameter_sigma(fit: FitResult, pose_means_g: np.ndarray,
                    mean_sigma_g: np.ndarray) -> tuple[float, float]:
    """Expected 1-sigma error of the largest offset element (g) and S element from the noise
    of the pose means (``mean_sigma_g`` per pose: reading std / sqrt(samples)), propagated
    through the linearised fit: cov = (J^T W J)^-1, r_k = |a_k|^2 - 1 has sigma 2 sigma_k.
    inf when the poses do not determine the model."""
    v_g = np.asarray(pose_means_g, float)
    jac = _jacobian(_pack(fit.offset_g, fit.scale, fit.model), v_g, fit.model)
    weights = 1.0 / (2.0 * np.maximum(np.asarray(mean_sigma_g, float), 1e-12)) ** 2
    try:
        cov = np.linalg.inv(jac.T @ (weights[:, None] * jac))
    except np.linalg.LinAlgError:
        return float("inf"), float("inf")
    sigma = np.sqrt(np.abs(np.diag(cov)))
    return float(sigma[:3].max()), float(sigma[3:].max())


def rms_norm_error_mg(acc_g: np.ndarray) -> float:
    """RMS of |a| - 1 g in mg over rows of (n, 3) readings."""
    norm = np.linalg.norm(np.asarray(acc_g, float), axis=1)
    return float(1000.0 * np.sqrt(np.mean((norm - 1.0) ** 2)))


def fit_accelerometer(pose_means_g: np.ndarray, *, model: str = FROSIO9) -> FitResult:
    """Fit the model to per-pose mean readings (n, 3) in g (n >= 9 for FROSIO9, >= 6 for AXIS6).

    Levenberg-Marquardt on the Frosio cost from the closed-form ellipsoid (or, failing
    that, from O = 0 and S = I / mean |v|). Raises ValueError on too few poses.
    """
    from scipy.optimize import least_squares

    v_g = np.asarray(pose_means_g, float)
    if model not in N_PARAMS:
        raise ValueError(f"unknown calibration model '{model}'")
    n_params = N_PARAMS[model]
    if v_g.ndim != 2 or v_g.shape[1] != 3 or v_g.shape[0] < n_params:
        raise ValueError(f"the {model} fit needs at least {n_params} poses, got {len(v_g)}")
    start = _ellipsoid_start(v_g) if model == FROSIO9 else None
    if start is None:
        start = (np.zeros(3), np.eye(3) / np.mean(np.linalg.norm(v_g, axis=1)))
    x0 = _pack(*start, model)
    # 'lm' needs at least as many residuals as unknowns, which the check above ensures.
    solution = least_squares(_residuals, x0, jac=_jacobian, args=(v_g, model), method="lm",
                             xtol=1e-12, ftol=1e-12, gtol=1e-12, max_nfev=2000)
    offset_g, scale = _unpack(solution.x, model)
    directions = v_g - offset_g
    return FitResult(model=model, offset_g=offset_g, scale=scale,
                     residual_before_mg=rms_norm_error_mg(v_g),
                     residual_after_mg=rms_norm_error_mg(directions @ scale.T),
                     poses=int(v_g.shape[0]),
                     condition_number=geometry_condition_number(directions @ scale.T,
                                                                model=model),
                     converged=bool(solution.success))
