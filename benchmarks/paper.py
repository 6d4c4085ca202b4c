"""Figures reported in the paper (Ishigaki et al., "Implicit Null-space Manifold Generation for
Redundant Robotic Systems"), keyed the way the reproduction report names its rows.

Times are in the paper's units (ms or s as noted); residuals in metres.
"""

# Table I: 3-DoF planar arm, 2-D position task. (method, beta or n) -> time_ms, coverage, residual, count
TABLE_I = {
    ("newton", 1.5): dict(time_ms=1.3, coverage=0.0056, residual=4.6e-5, count=11),
    ("newton", 1.0): dict(time_ms=1.4, coverage=0.0076, residual=2.4e-5, count=15),
    ("newton", 0.5): dict(time_ms=2.1, coverage=0.0148, residual=1.7e-5, count=29),
    ("newton", 0.1): dict(time_ms=7.7, coverage=0.0734, residual=4.0e-6, count=140),
    ("zigzag", 1.5): dict(time_ms=1.1, coverage=0.0052, residual=9.9e-4, count=11),
    ("zigzag", 1.0): dict(time_ms=1.3, coverage=0.0079, residual=8.0e-4, count=15),
    ("zigzag", 0.5): dict(time_ms=2.3, coverage=0.0146, residual=1.4e-4, count=29),
    ("zigzag", 0.1): dict(time_ms=10.1, coverage=0.0735, residual=4.0e-6, count=140),
    ("random_ik", 15): dict(time_ms=3.2, coverage=0.0080, residual=1.0e-6, count=15),
    ("random_ik", 30): dict(time_ms=6.5, coverage=0.0143, residual=1.0e-6, count=30),
    ("random_ik", 150): dict(time_ms=31.3, coverage=0.0525, residual=1.0e-6, count=150),
    ("random_ik", 300): dict(time_ms=63.3, coverage=0.0751, residual=1.0e-6, count=300),
}

# Table II: Newton sampling at beta = 0.5 and GP construction.
TABLE_II = {
    "planar3": dict(samples=29, sampling_ms=2.91, gp_ms=0.14),
    "panda": dict(samples=34, sampling_ms=8.43, gp_ms=0.14),
}

# Table III: Panda task families (end effector pointing down).
TABLE_III = {
    "line": dict(samples=3532, sampling_s=0.67, gp_s=0.52, rmse_m=2.56e-5),
    "rectangle": dict(samples=8738, sampling_s=1.59, gp_s=6.41, rmse_m=1.96e-5),
}

# Figures given in the text.
IN_TEXT = {
    "distance_rmse": 7.67e-3,  # GP distance vs dense ground truth, 3-DoF arm 1-D manifold
    "projection_ms": 0.04,  # one projection step incl. gradient and distance
    "ode_step": 0.05,  # fixed step an ODE tracer needs, per the paper's discussion
}
