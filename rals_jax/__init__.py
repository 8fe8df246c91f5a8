"""rals_jax: robot ball catching with anticipation (RALS), as vectorised JAX.

The pipeline, one module per stage: :mod:`~rals_jax.config` ->
:mod:`~rals_jax.launches` -> :mod:`~rals_jax.throws` -> :mod:`~rals_jax.noise`
-> (anticipation model) -> :mod:`~rals_jax.estimation` ->
:mod:`~rals_jax.catchpoint` -> :mod:`~rals_jax.kinematics` /
:mod:`~rals_jax.control` -> :mod:`~rals_jax.rollout`.

>>> import jax, rals_jax
>>> cfg = rals_jax.paper(snr_db=40.0, vmax_deg_s=135.0, switch_samples=20)
>>> launches = rals_jax.sample_launches(jax.random.key(0), 8, cfg)
>>> out = rals_jax.simulate(jax.random.key(1), launches, cfg, "oracle")
>>> out.caught.shape
(8,)
"""

from rals_jax.catchpoint import select_catch_point
from rals_jax.config import (
    Config,
    LaunchBox,
    Params,
    RobotParams,
    StaticConfig,
    make_launch_box,
    make_robot,
    paper,
    paper_robot,
)
from rals_jax.control import control_step, joint_velocity
from rals_jax.estimation import fit_parabola
from rals_jax.kinematics import forward_kinematics, inverse_kinematics, is_reachable, jacobian
from rals_jax.launches import LAUNCH_CLASSES, Launches, classify_launches, sample_launches
from rals_jax.noise import noisy_throws, unit_noise
from rals_jax.rollout import CAUSES, METHODS, Outcome, simulate, simulate_episode
from rals_jax.throws import TEMPLATE, synthesize_throw, synthesize_throws

__version__ = "0.1.0"

__all__ = [
    "CAUSES",
    "LAUNCH_CLASSES",
    "METHODS",
    "TEMPLATE",
    "Config",
    "LaunchBox",
    "Launches",
    "Outcome",
    "Params",
    "RobotParams",
    "StaticConfig",
    "classify_launches",
    "control_step",
    "fit_parabola",
    "forward_kinematics",
    "inverse_kinematics",
    "is_reachable",
    "jacobian",
    "joint_velocity",
    "make_launch_box",
    "make_robot",
    "noisy_throws",
    "paper",
    "paper_robot",
    "sample_launches",
    "select_catch_point",
    "simulate",
    "simulate_episode",
    "synthesize_throw",
    "synthesize_throws",
    "unit_noise",
]
