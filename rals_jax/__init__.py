"""rals_jax: robot ball catching with anticipation (RALS), as vectorised JAX.

The pipeline, in data-flow order (docs/algorithm.md, "How it is built"):
:mod:`~rals_jax.config` -> :mod:`~rals_jax.world` (launches, throws, the
ball's flight, the camera) -> :mod:`~rals_jax.estimate` (least squares, the
anticipation nets) -> :mod:`~rals_jax.robot` (kinematics, catch rules,
controller) -> :mod:`~rals_jax.sim` (a method as a composition of stages,
the step) -> :mod:`~rals_jax.engine` (the chunk runner, grids, results) ->
:mod:`~rals_jax.experiments` (the paper's sweeps, figures and claims).

>>> import jax, rals_jax
>>> cfg = rals_jax.paper(snr_db=40.0, vmax_deg_s=135.0, switch_samples=20)
>>> launches = rals_jax.sample_launches(jax.random.key(0), 8, cfg)
>>> out = rals_jax.simulate(jax.random.key(1), launches, cfg, "oracle")
>>> out.caught.shape
(8,)
"""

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
from rals_jax.devices import available_cores, use_all_cores
from rals_jax.distributed import init_processes
from rals_jax.engine.axes import GRID_AXES, Grid, axis_names
from rals_jax.engine.grid import evaluate_grid
from rals_jax.engine.results import load_results, paired_split, save_results, summarize, wilson_interval
from rals_jax.engine.simulate import simulate, simulate_episode, trace_episodes
from rals_jax.estimate.anticipation import (
    MLP,
    Predictor,
    Scaler,
    SNRMismatchWarning,
    Trained,
    TrainedModels,
    as_predictor,
    make_predictor,
    predict_release,
)
from rals_jax.estimate.datasets import features, make_dataset, make_splits, split_dataset
from rals_jax.estimate.least_squares import LEAST_SQUARES, FlightEstimator, fit_parabola
from rals_jax.estimate.model_io import load_models, save_models
from rals_jax.estimate.training import early_stop_update, train_models
from rals_jax.robot.catching import NEAREST_REACHABLE, TIME_AWARE, CatchRule, select_catch_point
from rals_jax.robot.ceiling import any_policy_ceiling, latest_start_time
from rals_jax.robot.control import SATURATED_JACOBIAN, Controller, control_step, joint_velocity
from rals_jax.robot.kinematics import forward_kinematics, inverse_kinematics, is_reachable, jacobian
from rals_jax.sim.episode import Trace
from rals_jax.sim.methods import (
    CLASSICAL,
    FUSED_RALS,
    FUSED_TIME,
    HARD_SWITCH,
    KALMAN_CLASSICAL,
    METHODS,
    NO_SWITCH,
    ORACLE,
    PAPER_WORLD,
    RALS,
    Method,
    SwitchRule,
    World,
)
from rals_jax.sim.outcome import CAUSES, Outcome
from rals_jax.version import __version__ as __version__
from rals_jax.world.flight import (
    DRAG,
    LIGHT_BALL_K,
    PARABOLA,
    TENNIS_BALL_K,
    BallModel,
    drag_k,
    path_reachable,
    tennis_ball,
)
from rals_jax.world.launches import LAUNCH_CLASSES, Launches, classify_launches, sample_launches
from rals_jax.world.sensing import CAMERA, LOSSY_CAMERA, Observer, noisy_throws, unit_noise
from rals_jax.world.throws import TEMPLATE, synthesize_throw, synthesize_throws

#: The paper pipeline's public names (rals_jax.experiments, the layer on top): imported on first use, so that
#: ``import rals_jax`` loads the core only (matplotlib and the paper's figures are not needed to simulate).
_LAZY = {
    "compare_baselines": "rals_jax.experiments.studies",
    "extrapolate_release": "rals_jax.experiments.studies",
    "mse_vs_hidden": "rals_jax.experiments.studies",
    "mse_vs_memory": "rals_jax.experiments.studies",
    "noisy_copies_prediction": "rals_jax.experiments.studies",
    "ridge_baseline": "rals_jax.experiments.studies",
    "load_sweep": "rals_jax.experiments.sweep",
    "paper_grids": "rals_jax.experiments.sweep",
}


def __getattr__(name: str):
    if name in _LAZY:
        import importlib

        value = getattr(importlib.import_module(_LAZY[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'rals_jax' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY))


__all__ = [
    "tennis_ball",
    "path_reachable",
    "TIME_AWARE",
    "FUSED_RALS",
    "FUSED_TIME",
    "KALMAN_CLASSICAL",
    "NO_SWITCH",
    "DRAG",
    "LIGHT_BALL_K",
    "TENNIS_BALL_K",
    "drag_k",
    "LOSSY_CAMERA",
    "CAMERA",
    "CLASSICAL",
    "HARD_SWITCH",
    "LEAST_SQUARES",
    "NEAREST_REACHABLE",
    "ORACLE",
    "PAPER_WORLD",
    "PARABOLA",
    "RALS",
    "SATURATED_JACOBIAN",
    "BallModel",
    "CatchRule",
    "Controller",
    "FlightEstimator",
    "Method",
    "Observer",
    "SwitchRule",
    "World",
    "any_policy_ceiling",
    "axis_names",
    "latest_start_time",
    "CAUSES",
    "GRID_AXES",
    "LAUNCH_CLASSES",
    "METHODS",
    "MLP",
    "TEMPLATE",
    "Config",
    "Grid",
    "LaunchBox",
    "Launches",
    "Outcome",
    "Params",
    "Predictor",
    "RobotParams",
    "Scaler",
    "SNRMismatchWarning",
    "StaticConfig",
    "Trace",
    "Trained",
    "TrainedModels",
    "classify_launches",
    "compare_baselines",
    "control_step",
    "early_stop_update",
    "evaluate_grid",
    "extrapolate_release",
    "features",
    "fit_parabola",
    "forward_kinematics",
    "inverse_kinematics",
    "is_reachable",
    "jacobian",
    "joint_velocity",
    "load_models",
    "load_results",
    "load_sweep",
    "make_dataset",
    "make_launch_box",
    "make_predictor",
    "make_robot",
    "make_splits",
    "mse_vs_hidden",
    "mse_vs_memory",
    "noisy_copies_prediction",
    "noisy_throws",
    "paired_split",
    "paper_grids",
    "paper",
    "paper_robot",
    "predict_release",
    "ridge_baseline",
    "sample_launches",
    "save_models",
    "save_results",
    "select_catch_point",
    "simulate",
    "simulate_episode",
    "split_dataset",
    "summarize",
    "synthesize_throw",
    "synthesize_throws",
    "trace_episodes",
    "train_models",
    "unit_noise",
    "use_all_cores",
    "init_processes",
    "as_predictor",
    "available_cores",
    "wilson_interval",
]
