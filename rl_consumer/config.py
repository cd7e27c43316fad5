"""Every setting of the G1 running task and its PPO training, as plain dataclasses (mjlab-style).

One file, so that what is trained can be read in one place: the physics rates, commands, randomization ranges,
the paper's reward table, the CLF design, observations and noise, terminations, and the rsl-rl settings. Numbers
marked "paper" come from the text of arXiv 2509.19573, "code" from the authors' public repository; the rest are
our choices (the paper does not give them) and say so.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

REPO_ROOT = Path(__file__).resolve().parents[1]
DEFAULT_LIBRARY = REPO_ROOT / "library" / "g1_run.h5"


@dataclass
class SimConfig:
    physics_dt: float = 0.005  # code: 200 Hz
    decimation: int = 4  # code: 50 Hz policy
    episode_length_s: float = 20.0  # code
    num_threads: int = 0  # physics threads of MuJoCo's batch, the caller's included; 0 = one per CPU core
    # ours: links other than the feet collide as capsules fitted to their meshes ("meshes": the meshes themselves,
    # a 34 MB model instead of 75 kB, physics ~1.5x slower); see rl_consumer/collision.py
    body_collision: str = "capsules"
    # ours: the step's tensor work compiled by torch.compile, one graph per step function (static shapes); the
    # first env of a process compiles it at its first step (`python benchmarks/env.py --compilers torch eager`)
    compile: bool = True
    # ours: the physics engine, "cpu" (C MuJoCo's batch) or "warp" (mujoco-warp on EnvConfig.device; the extra
    # ".[warp]")
    backend: str = "cpu"

    @property
    def policy_dt(self) -> float:
        return self.physics_dt * self.decimation


@dataclass
class CommandConfig:
    vx_range: tuple[float, float] = (1.1, 3.0)  # paper
    vy_range: tuple[float, float] = (-0.5, 0.5)  # paper
    wz_range: tuple[float, float] = (-0.5, 0.5)  # paper
    standing_fraction: float = 0.02  # paper: 2% of the environments stand
    lateral_probability: float = 0.25  # ours: share of running commands with an isolated v_y ≠ 0
    yaw_probability: float = 0.25  # ours: share with an isolated ω_z ≠ 0
    straight_running_fraction: float = 0.3  # ours: share of environments with the PD layer in the loop
    resample_interval_s: tuple[float, float] = (4.0, 8.0)  # code
    interpolate: bool = False  # True: interpolate between neighbouring gaits instead of the nearest one
    fixed_vx: tuple[float, ...] = ()  # evaluation: env i always runs at fixed_vx[i % len] (no standing, no v_y/ω_z)


@dataclass
class StraightRunningConfig:
    """The paper's layered controller: PD loops on lateral position and heading that command v_y and ω_z."""

    kp_lateral: float = 1.5  # code
    kd_lateral: float = 0.3  # code
    kp_yaw: float = 1.0  # ours (not published)
    kd_yaw: float = 0.1  # ours (not published)


@dataclass
class RandomizationConfig:
    """Ranges of the per-episode physics randomization (paper lists the quantities, not the ranges: ours,
    close to mjlab's G1 velocity task)."""

    enabled: bool = True
    torso_com_offset: float = 0.025  # m, uniform ± on each axis
    torso_added_mass: tuple[float, float] = (-1.0, 3.0)  # kg
    kp_scale: tuple[float, float] = (0.9, 1.1)
    kd_scale: tuple[float, float] = (0.9, 1.1)
    contact_timeconst: tuple[float, float] = (0.01, 0.03)  # s: contact softness (MuJoCo solref[0])
    contact_dampratio: tuple[float, float] = (0.5, 1.0)  # below 1 the contact bounces (restitution)
    joint_friction: tuple[float, float] = (0.0, 0.3)  # N m, dry friction on every joint
    armature_scale: tuple[float, float] = (0.9, 1.1)
    ground_friction: tuple[float, float] = (0.4, 1.2)
    push_interval_s: tuple[float, float] = (4.0, 8.0)
    push_velocity: float = 0.75  # code: ± m/s added to the base's horizontal velocity


@dataclass
class RewardWeights:
    """Table I of the paper (signs are in the reward functions: penalties are subtracted)."""

    torque: float = 1e-5
    action_rate: float = 1e-3
    torque_limit: float = 1.0
    joint_limit: float = 1.0
    clf_tracking: float = 10.0
    clf_decay: float = 1.0
    holonomic_position: float = 4.0
    holonomic_velocity: float = 2.0
    contact: float = 3.0
    velocity_tracking: float = 0.0  # ours, not in the paper (0 there): exp(-(v_x - v_cmd)² / σ²)


@dataclass
class ClfConfig:
    """V = ηᵀPη with P from the CARE of the block-diagonal double integrator (code), per-output weights."""

    q_weights: dict[str, tuple[float, float]] = field(
        default_factory=lambda: {
            "com": (1.0, 1.0),
            "frame_position": (1.0, 1.0),
            "frame_rpy": (1.0, 1.0),
            "joint": (3.0, 0.1),
        }
    )  # code: (position, rate) weight per output kind
    q_overrides: dict[str, tuple[float, float]] = field(default_factory=dict)  # by output name
    r_weight: float = 0.05  # code: R 0.01-0.1
    decay_rate: float = 0.5  # λ (code: alpha)
    # Kernel widths, code: σ_v = λmax(P) η_max², σ_v̇ = 2‖P‖ η_max η̇_max + λ λmax(P) η_max². The code's base value
    # η_max = 0.3 saturates exp(-V/σ_v) at 0 for 27 outputs (V ~ 2 already at small errors); its running task
    # uses η_max = 12, η̇_max = 24, which keeps both terms informative over the errors seen in training.
    eta_max: float = 12.0
    eta_dot_max: float = 24.0


@dataclass
class RewardConfig:
    weights: RewardWeights = field(default_factory=RewardWeights)
    clf: ClfConfig = field(default_factory=ClfConfig)
    clf_decay: bool = True  # False: tracking-only reward (the paper's ablation)
    sigma_position: float = 0.05  # m, holonomic position kernel (ours)
    sigma_velocity: float = 0.5  # holonomic velocity kernel on the 6-D stance-foot twist (ours)
    sigma_contact: float = 100.0  # N, flight contact-force kernel (ours)
    sigma_speed: float = 0.25  # m/s, forward-speed kernel of the (ours) velocity_tracking term


@dataclass
class ObservationConfig:
    noise: bool = True
    ang_vel_noise: float = 0.2  # uniform ± (mjlab G1 values)
    gravity_noise: float = 0.05
    joint_pos_noise: float = 0.01
    joint_vel_noise: float = 1.5
    contact_threshold: float = 1.0  # N: a foot with more normal force is "in contact"


@dataclass
class ActionConfig:
    """What an action means. "default_pose" (paper): joint targets default + scale · a. "residual" (ours): targets
    q_ref(φ, v_cmd) + scale · a around the library's joint trajectory, with its torques and rates fed forward
    through the PD target (rl_consumer/joint_reference.py), so a = 0 plays the reference through the PD loop."""

    mode: str = "default_pose"
    scale: float = 1.0  # times the G1 action scale 0.25 τmax / kp
    feedforward: bool = True  # residual only: τ_ff and kd q̇_ref folded into the target

    def __post_init__(self) -> None:
        if self.mode not in ACTION_MODES:
            raise ValueError(f"action mode must be one of {', '.join(ACTION_MODES)}, not {self.mode!r}")
        if not self.scale > 0:
            raise ValueError(f"action scale must be > 0, not {self.scale}")


ACTION_MODES = ("default_pose", "residual")


@dataclass
class TerminationConfig:
    min_base_height: float = 0.4  # m: pelvis lower than this is a fall
    illegal_contact: bool = True  # a body other than the feet touching the ground is a fall
    max_speed: float = 1e3  # |qvel| above this counts as unstable physics
    # ours: an episode whose CLF value V exceeds this has lost the gait (counted as a fall); inf: never
    max_clf_value: float = float("inf")


@dataclass
class InitConfig:
    reference_state_probability: float = 0.5  # reset onto a random library state (ours: speeds up learning)
    joint_noise: float = 0.05  # rad, uniform ± around the default pose otherwise


@dataclass
class EnvConfig:
    num_envs: int = 64
    seed: int = 0
    library: str = str(DEFAULT_LIBRARY)
    robot_file: str | None = None  # default: robots/<library robot>/robot.yaml
    device: str = "cpu"
    sim: SimConfig = field(default_factory=SimConfig)
    commands: CommandConfig = field(default_factory=CommandConfig)
    straight: StraightRunningConfig = field(default_factory=StraightRunningConfig)
    randomization: RandomizationConfig = field(default_factory=RandomizationConfig)
    rewards: RewardConfig = field(default_factory=RewardConfig)
    observations: ObservationConfig = field(default_factory=ObservationConfig)
    terminations: TerminationConfig = field(default_factory=TerminationConfig)
    actions: ActionConfig = field(default_factory=ActionConfig)
    init: InitConfig = field(default_factory=InitConfig)


# ------------------------------------------------------------------------------------------ PPO (rsl-rl)
@dataclass
class PolicyConfig:
    hidden_dims: tuple[int, ...] = (512, 256, 128)  # code
    activation: str = "elu"  # paper
    obs_normalization: bool = True  # ours: observations are unscaled, rsl-rl normalizes them
    init_std: float = 1.0
    zero_output: bool = False  # ours: the actor's output layer starts at zero (rl_consumer/policy_init.py)


@dataclass
class PPOConfig:
    num_learning_epochs: int = 5  # code
    num_mini_batches: int = 4  # code
    clip_param: float = 0.2  # code
    gamma: float = 0.99  # code
    lam: float = 0.95  # code
    value_loss_coef: float = 1.0
    entropy_coef: float = 0.008  # code
    learning_rate: float = 1e-3  # code
    max_grad_norm: float = 1.0
    schedule: str = "adaptive"  # code
    desired_kl: float = 0.01  # code
    use_clipped_value_loss: bool = True


@dataclass
class TrainConfig:
    env: EnvConfig = field(default_factory=EnvConfig)
    policy: PolicyConfig = field(default_factory=PolicyConfig)
    ppo: PPOConfig = field(default_factory=PPOConfig)
    num_steps_per_env: int = 24  # code
    iterations: int = 5000
    save_interval: int = 100
    log_dir: str = str(REPO_ROOT / "logs" / "rl_consumer")
    run_name: str = ""
    recipe: str = "paper"  # what apply_recipe set up (see RECIPES)

    def rsl_rl(self) -> dict[str, Any]:
        """The train_cfg dictionary OnPolicyRunner expects (rsl-rl 5.x)."""
        model = {
            "class_name": "MLPModel",
            "hidden_dims": list(self.policy.hidden_dims),
            "activation": self.policy.activation,
            "obs_normalization": self.policy.obs_normalization,
        }
        return {
            "num_steps_per_env": self.num_steps_per_env,
            "save_interval": self.save_interval,
            "run_name": self.run_name,
            "logger": "tensorboard",
            "obs_groups": {"actor": ["policy"], "critic": ["critic"]},
            "algorithm": {"class_name": "PPO", **dataclasses.asdict(self.ppo)},
            "actor": {
                **model,
                "distribution_cfg": {"class_name": "GaussianDistribution", "init_std": self.policy.init_std},
            },
            "critic": dict(model),
        }


# ------------------------------------------------------------------------------------------ recipes
def _paper(cfg: TrainConfig) -> None:
    """The paper's setup as the fields' defaults say: joint targets around the default pose, std 1."""


def _residual(cfg: TrainConfig) -> None:
    """Ours, for 2 CPU cores: the library's joint trajectory with its torques is the zero action, so the policy
    learns only feedback, starting from exactly the reference (a zero output layer). Episodes start on the gait
    (any phase, q and v), straight commands over the speeds the evaluation asks for, exploration of half the
    paper's action scale at std 0.5 (the reference played with that noise falls no sooner than without it) and no
    entropy bonus to hold it up, a network and batch sized for 128 environments. On 2 cores the update size
    decides: at the paper's KL target of 0.01 with 4 mini-batches the adaptive learning rate sat on its 1e-5 floor
    and nothing was learned; a target of 0.03 with 2 mini-batches of 1536 samples learns (rl_consumer/README.md)."""
    env = cfg.env
    env.num_envs = 128
    env.actions = ActionConfig(mode="residual", scale=0.5, feedforward=True)
    env.init.reference_state_probability = 1.0
    env.commands.vx_range = (1.4, 2.6)
    env.commands.lateral_probability = env.commands.yaw_probability = 0.0
    env.commands.straight_running_fraction = 0.0
    cfg.policy.hidden_dims = (256, 256, 128)
    cfg.policy.init_std = 0.5
    cfg.policy.zero_output = True
    cfg.ppo.entropy_coef = 0.0
    cfg.ppo.desired_kl = 0.03
    cfg.ppo.num_mini_batches = 2


RECIPES = {"paper": _paper, "residual": _residual}


def apply_recipe(cfg: TrainConfig, name: str) -> TrainConfig:
    """Set ``cfg`` up for recipe ``name`` (one of RECIPES); settings given afterwards override it."""
    if name not in RECIPES:
        raise ValueError(f"unknown recipe {name!r}: expected one of {', '.join(RECIPES)}")
    RECIPES[name](cfg)
    cfg.recipe = name
    return cfg


def to_dict(cfg: Any) -> dict[str, Any]:
    return dataclasses.asdict(cfg)


def from_dict(cls: type, data: dict[str, Any]) -> Any:
    """Rebuild a (nested) config dataclass from `to_dict` output, e.g. the config.json beside a checkpoint."""
    kwargs = {}
    hints = {f.name: f for f in dataclasses.fields(cls)}
    for key, value in data.items():
        if key not in hints:
            continue
        sub = _dataclass_type(cls, key)
        if sub is not None and isinstance(value, dict):
            kwargs[key] = from_dict(sub, value)
        elif isinstance(value, list):  # JSON has no tuples
            kwargs[key] = tuple(value)
        elif isinstance(value, dict):
            kwargs[key] = {k: tuple(v) if isinstance(v, list) else v for k, v in value.items()}
        else:
            kwargs[key] = value
    return cls(**kwargs)


def load_run_config(run_dir: str | Path) -> TrainConfig:
    """The TrainConfig a run was trained with: the config.json that train.py writes beside its checkpoints."""
    import json

    path = Path(run_dir) / "config.json"
    if not path.is_file():
        raise FileNotFoundError(f"{path} missing: a run directory holds the config.json train.py writes")
    data = json.loads(path.read_text())
    sim = data.setdefault("env", {}).setdefault("sim", {})
    if "body_collision" not in sim:  # saved before links collided as capsules: it trained on the meshes
        sim["body_collision"] = "meshes"
    cfg = from_dict(TrainConfig, data)
    cfg.env.library = str(_library_path(cfg.env.library))
    return cfg


def _library_path(library: str) -> Path:
    """A run's library as config.json names it; a relative name that is not there from the working directory is
    the repository's (the shipped policy names ``library/g1_run.h5``, and runs from anywhere)."""
    path = Path(library)
    if path.is_absolute() or path.exists() or not (REPO_ROOT / path).exists():
        return path
    return REPO_ROOT / path


def _dataclass_type(cls: type, name: str) -> type | None:
    default = {f.name: f for f in dataclasses.fields(cls)}[name]
    if default.default_factory is not dataclasses.MISSING:  # type: ignore[misc]
        value = default.default_factory()  # type: ignore[misc]
        if dataclasses.is_dataclass(value):
            return type(value)
    return None
