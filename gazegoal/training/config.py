"""What a training run is: its configuration (the flags of ``train/bc.py``), validated, and the
command line generated from it.

Every field carries its help text; :func:`parse_config` turns any such dataclass into an argparse
command line (booleans as ``--flag/--no-flag``), so a script's flags, their defaults and their help
have one home. Validation lives in ``__post_init__``: a configuration built in Python
(``train/compare.py`` builds one per setting and seed) is checked exactly as one parsed from flags.

    >>> config = TrainConfig(goals="fixed", horizon=5, task="MoveFlask")
    >>> config.dataset
    'data/moveflask-200.hdf5'
    >>> config.goal_spec
    GoalSpec(goals='fixed', horizon=5, source='learned', slack=10, images=None, clip_pretrained='laion2b_s34b_b79k')
    >>> TrainConfig(chunk=0)
    Traceback (most recent call last):
    ...
    ValueError: --chunk: expected an integer >= 1, got 0
"""

from __future__ import annotations

import argparse
import importlib
import math
from dataclasses import MISSING, dataclass, field, fields, replace
from pathlib import Path

from gazegoal.constants import DEFAULT_LOOP, EXACT_LOOPS, LOOPS, VALID_FRACTION, parse_size
from gazegoal.envs.placements import MID_TASK_HANDS, REGIONS, TRAIN, regions
from gazegoal.envs.tasks import TASKS, task_class
from gazegoal.goals.schemes import DEFAULT_HORIZON, DEFAULT_SLACK, GOAL_IMAGES, SCHEMES, GoalSpec, GoalSpecError
from gazegoal.segmentation.features import DEFAULT_PRETRAINED

# what --ray ADDRESS names besides "local" (a Ray instance started on this machine): a cluster
RAY_ADDRESSES = ("auto", "HOST:6379", "ray://HOST:10001")
SELECTIONS = ("rollouts", "nll")  # how the kept epoch is chosen (--select)
LR_SCHEDULES = ("constant", "cosine")  # --lr-schedule
LEARNED_STARTS = ("fresh", "test-set", "validation")  # --learned-starts
GOAL_INPUTS = ("absolute", "relative")  # --goal-input
TEST_SEED = 1_000_000  # the first seed of a test set's collection: past any training collection's
# the field of TrainConfig that gives each GoalSpec field: flat flags, as run names hash them (runs.py)
GOAL_FIELDS = {"goals": "goals", "horizon": "horizon", "source": "goal_source", "slack": "goal_slack",
               "images": "goal_images", "clip_pretrained": "clip_pretrained"}


def _loop_suffix(control_loop: str) -> str:
    """The fast loop's demos are other demos (its torques round differently): files of their own."""
    return "" if control_loop in EXACT_LOOPS else f"-{control_loop}"


def default_dataset(task: str, demos: int, control_loop: str = DEFAULT_LOOP) -> str:
    """Where a run's demos are collected when no dataset is named (``data/opencap-200.hdf5``;
    ``data/opencap-200-fast.hdf5`` under the fast loop)."""
    return f"data/{task.lower()}-{demos}{_loop_suffix(control_loop)}.hdf5"


def default_test_dataset(task: str, demos: int, control_loop: str = DEFAULT_LOOP) -> str:
    """Where a task's test demos are collected (from :data:`TEST_SEED`) when no test set is named."""
    return f"data/{task.lower()}-test-{demos}{_loop_suffix(control_loop)}.hdf5"


def region_test_dataset(test_dataset: str, region: str) -> str:
    """Where the test demos of placement region ``region`` are: beside the training region's test set
    ``test_dataset``, named for the region (``data/opencap-test-50-y-2cm.hdf5``)."""
    if region == TRAIN:
        return test_dataset
    path = Path(test_dataset)
    return str(path.with_name(f"{path.stem}-{region}{path.suffix}"))


class Role:
    """What a TrainConfig field is to a run: gazegoal.training.runs names runs and evaluations by it."""

    POLICY = "policy"  # shapes the policy: the run's name
    DATA = "data"  # shapes the policy through the demos alone, which the run's data fingerprint covers
    ROLLOUTS = "rollouts"  # changes the rollouts: the evaluation's name, the run's when rollouts choose its checkpoint
    EVALUATION = "evaluation"  # changes the evaluation alone: its name
    BUDGET = "selection budget"  # how much the rollout selection runs: the run's name under --select rollouts alone
    TEST_SET = "test set"  # which test set: its fingerprint names the evaluations that run on it
    IGNORED = "ignored"  # changes neither the policy nor its rollouts


def arg(default, help: str, const=None, role: str = Role.POLICY, added=MISSING):
    """A configuration field: its default, its help text (``const``: the value of the flag given
    without one), its :class:`Role` in a run (TrainConfig's fields) and, for a field added after
    runs were first named, the value those runs had (``added``): the field enters a name only away
    from it, so a run made before the field existed keeps its name."""
    metadata = {"help": help, "const": const, "role": role}
    if added is not MISSING:
        metadata["added"] = added
    return field(default=default, metadata=metadata)


def flag(name: str) -> str:
    return f"--{name.replace('_', '-')}"


@dataclass
class TrainConfig:
    """One goal-conditioned behaviour-cloning run: its data, goal scheme, training and evaluation."""

    goals: str = arg("gaze", f"goal scheme: {' | '.join(SCHEMES)}")
    horizon: int = arg(DEFAULT_HORIZON, "sub-goal horizon of the fixed scheme, in steps")
    task: str = arg("OpenCap", f"task: {' | '.join(TASKS)}")
    dataset: str = arg("", "HDF5 dataset; default data/<task>-<demos>.hdf5 (collected when missing)", role=Role.DATA)
    demos: int = arg(200, "demos to collect when the dataset does not exist", role=Role.DATA)
    action_noise: float = arg(0.1, "DART noise of that collection (the labels stay the expert's)", role=Role.DATA)
    goal_source: str = arg("learned", "where sub-goals come from at test time: demo (held-out demos) | "
                                      "learned (a predictor fitted on the training demos) | learned-windows (learned, a "
                                      "fixed horizon given one map per window index: hypotheses.md E2)",
                           role=Role.EVALUATION)
    goal_slack: int = arg(DEFAULT_SLACK, "steps a rollout may spend past a sub-goal's segment length before the next",
                          role=Role.ROLLOUTS)
    seed: int = arg(0, "training seed (also the first episode seed of the evaluation)")
    epochs: int = arg(100, "training epochs (--select chooses the one kept)")
    select: str = arg("rollouts", "how the kept epoch is chosen: rollouts (most successes, then most sub-tasks done, "
                                  "on the validation demos' initial states) | nll (lowest validation NLL, robomimic's)",
                      added="nll")
    select_every: int = arg(20, "epochs between selection rollouts (the last epoch is always checked)",
                            role=Role.BUDGET)
    select_episodes: int = arg(10, "selection rollouts per check, at most one per validation demo", role=Role.BUDGET)
    batch_size: int = arg(256, "minibatch size")
    lr: float = arg(1e-3, "Adam learning rate")
    lr_schedule: str = arg("cosine", "learning rate over the epochs: cosine (decayed to 0 at the last) | constant",
                           added="constant")
    ema: float = arg(0.999, "decay per minibatch of an exponential moving average of the weights, which is what is "
                          "validated, selected and kept (Diffusion Policy's); 0: the raw weights", added=0.0)
    chunk: int = arg(10, "actions predicted per step (ACT's action chunks); rollouts average their overlap; "
                               "1: a policy SB3 can fine-tune on the env as it is", added=1)
    goal_input: str = arg("absolute", "what the policy sees of its sub-goal: absolute (the goal vector) | relative (the "
                                      "goal minus the achieved goal, per dimension); a policy without goals sees neither, "
                                      "so its run is the same under both", added="absolute")
    goal_noise: float = arg(0.5, "std of Gaussian noise added to training goals, in the goals' own stds", added=0.0)
    valid_fraction: float = arg(VALID_FRACTION, "fraction of the dataset's demos held out for validation and demo goals")
    eval_episodes: int = arg(50, "evaluation rollouts (0: train only)", role=Role.EVALUATION)
    eval_placements: str = arg(TRAIN, "comma-separated placement regions the policy is evaluated in, each into its own "
                                      "evaluation folder: train (the training ranges) or another of the task's regions "
                                      f"(gazegoal.envs.placements: {', '.join(r.name for r in REGIONS if r.kind != TRAIN)});"
                                      " fresh placements from the region for learned goals, demo goals from that region's "
                                      "test set (--test-dataset's name with -<region>, collected when missing)",
                               role=Role.EVALUATION, added=TRAIN)
    learned_starts: str = arg("fresh", "where episodes of the learned sources start: fresh (placements drawn in the "
                                       "region from the episode seeds) | test-set (the region's test-set initial "
                                       "states, those demo goals start from: the generalisation study's pairing) | "
                                       "validation (the validation demos' initial states, each once in as many episodes: "
                                       "choosing between policies with learned goals, never a test)",
                              role=Role.EVALUATION, added="fresh")
    start_subtask: int = arg(0, "start every evaluation episode mid-task, where its test demo's true sub-task K >= 1 "
                                f"begins, the free hands moved by the {MID_TASK_HANDS} region's offset (hypotheses.md, "
                                "R1); scored on finishing the task; needs demo starts (--goal-source demo, or "
                                "--learned-starts test-set)",
                             role=Role.EVALUATION, added=0)
    test_demos: int = arg(50, "demos of the test set that demo goals are evaluated on with --select rollouts (the "
                              "validation demos chose the checkpoint) or outside the training region",
                          role=Role.TEST_SET)
    test_dataset: str = arg("", "that test set; default data/<task>-test-<test-demos>.hdf5, collected from seed "
                                f"{TEST_SEED} when missing", role=Role.TEST_SET)
    max_steps: int = arg(0, "episode step limit; 0: the task's registered limit", role=Role.ROLLOUTS)
    control_loop: str = arg(DEFAULT_LOOP, "physics substeps of the rollouts and of the default datasets' collection: "
                                          "lean (robosuite's torques bit for bit) | fast (compiled, equal to rounding: "
                                          "its own data/<task>-<demos>-fast.hdf5) | stock (robosuite's loop)",
                            role=Role.ROLLOUTS, added="lean")
    workers: int = arg(2, "processes for collection and evaluation", role=Role.IGNORED)
    binary_gripper: bool = arg(True, "threshold the cloned gripper command at 0 (the demos' are +-1)",
                               role=Role.ROLLOUTS)
    goal_images: str = arg("none", f"the goal frame's image as an extra input: none | {' | '.join(GOAL_IMAGES)}")
    clip_pretrained: str = arg(DEFAULT_PRETRAINED, "open_clip tag or checkpoint for --goal-images clip (none: random "
                                                   "weights)")
    image_size: str = arg("96x54", "WxH rendered when --goal-images needs frames and the dataset has none")
    videos: int = arg(0, "GIFs of the first N evaluation episodes (head camera)", role=Role.IGNORED)
    rerun: int = arg(0, "Rerun recordings (.rrd) of the first N evaluation episodes: the current sub-goal, its "
                        "switches, progress and outcome per step (needs the view extra)", role=Role.IGNORED)
    tensorboard: bool = arg(False, "log the losses to <run>/tb (needs the tensorboard package)", role=Role.IGNORED)
    out: str = arg("runs", "folder of the run folders", role=Role.IGNORED)
    ray: str = arg("", "evaluate in chunks on Ray: --ray (a local instance) or --ray ADDRESS (a cluster: "
                       f"{', '.join(RAY_ADDRESSES)}); the same episodes as without", const="local", role=Role.IGNORED)
    verbose: bool = arg(False, "also progress notes and robosuite's warnings on stderr", role=Role.IGNORED)
    debug: bool = arg(False, "an error's full traceback instead of its one line", role=Role.IGNORED)

    def __post_init__(self):
        self.dataset = self.dataset or default_dataset(self.task, self.demos, self.control_loop)
        self.test_dataset = self.test_dataset or default_test_dataset(self.task, self.test_demos, self.control_loop)
        # goal_images in the flag's words (none for None); GoalSpec checks the rest
        choices = {"task": tuple(TASKS), "control_loop": LOOPS, "goal_images": ("none", *GOAL_IMAGES),
                   "select": SELECTIONS, "lr_schedule": LR_SCHEDULES,
                   "learned_starts": LEARNED_STARTS, "goal_input": GOAL_INPUTS}
        for name, allowed in choices.items():
            if getattr(self, name) not in allowed:
                raise ValueError(f"{flag(name)}: expected one of {', '.join(allowed)}, got {getattr(self, name)!r}")
        try:
            self.goal_spec  # made to be checked, its refusals named by the flags
        except GoalSpecError as exc:
            raise exc.named({field: flag(name) for field, name in GOAL_FIELDS.items()}) from None
        for name in ("epochs", "batch_size", "workers", "chunk", "demos", "select_every", "select_episodes", "test_demos"):
            if getattr(self, name) < 1:
                raise ValueError(f"{flag(name)}: expected an integer >= 1, got {getattr(self, name)}")
        for name in ("eval_episodes", "max_steps", "videos", "rerun", "seed", "start_subtask"):
            if getattr(self, name) < 0:
                raise ValueError(f"{flag(name)}: expected an integer >= 0, got {getattr(self, name)}")
        for name in ("goal_noise", "action_noise"):
            if not (math.isfinite(getattr(self, name)) and getattr(self, name) >= 0):
                raise ValueError(f"{flag(name)}: expected a finite number >= 0, got {getattr(self, name)}")
        names = self.eval_placements.split(",")
        # the training region is every task's; naming another imports the task's class (robosuite)
        known = list(regions(task_class(self.task))) if set(names) != {TRAIN} else [TRAIN]
        for name in names:
            if name not in known:
                raise ValueError(f"--eval-placements: expected one of {', '.join(known)} ({self.task}), got {name!r}")
        if len(set(names)) < len(names):
            raise ValueError(f"--eval-placements: expected each region once, got {self.eval_placements!r}")
        if self.start_subtask:
            self._check_mid_task()
        if self.learned_starts == "validation" and (self.goal_source == "demo" or set(names) != {TRAIN}):
            raise ValueError(f"--learned-starts validation: expected a learned goal source (its selection rollouts "
                             f"are demo goals' validation) in the training region, where the validation demos lie, "
                             f"got --goal-source {self.goal_source} --eval-placements {self.eval_placements}")
        if Path(self.test_dataset).resolve() == Path(self.dataset).resolve():
            raise ValueError(f"--test-dataset: expected demos apart from the training set, got --dataset's own "
                             f"{self.dataset!r}")
        if not (math.isfinite(self.lr) and self.lr > 0):
            raise ValueError(f"--lr: expected a finite number > 0, got {self.lr}")
        if not 0 <= self.ema < 1:
            raise ValueError(f"--ema: expected a number in [0, 1), got {self.ema}")
        if not 0 < self.valid_fraction < 1:
            raise ValueError(f"--valid-fraction: expected a number in (0, 1), got {self.valid_fraction}")
        try:
            parse_size(self.image_size)
        except ValueError as exc:
            raise ValueError(f"--image-size: {exc}") from None
        for name, package, extra in (("tensorboard", "tensorboard", "tb"), ("ray", "ray", "ray")):
            if getattr(self, name):
                try:
                    importlib.import_module(package)
                except ImportError:
                    raise ValueError(f"{flag(name)}: needs the {package} package: pip install -e '.[{extra}]'") from None
        if self.rerun:  # named before training, not once the policy is trained
            try:
                importlib.import_module("rerun")
            except ImportError:
                from gazegoal.view import MISSING_EXTRA

                raise ValueError(f"--rerun: {MISSING_EXTRA}") from None

    def _check_mid_task(self) -> None:
        """A mid-task start needs a demo to start from and a sub-task of the task's to start at."""
        if self.goal_source != "demo" and self.learned_starts != "test-set":
            raise ValueError(f"--start-subtask {self.start_subtask}: expected episodes that start from test demos "
                             f"(--goal-source demo, or --learned-starts test-set), got --learned-starts "
                             f"{self.learned_starts}")
        count = len(task_class(self.task).subtasks)
        if self.start_subtask >= count:
            raise ValueError(f"--start-subtask: expected 1 to {count - 1} ({self.task} has {count} sub-tasks), "
                             f"got {self.start_subtask}")

    @property
    def goal_spec(self) -> GoalSpec:
        """The run's goals as ``gym.make`` takes them (:data:`GOAL_FIELDS`), the flags' word none as None."""
        values = {field: getattr(self, name) for field, name in GOAL_FIELDS.items()}
        return GoalSpec(**values | {field: None for field in ("images", "clip_pretrained") if values[field] == "none"})

    @property
    def relative_goal(self) -> bool:
        """Whether the policy sees its sub-goal relative to the achieved goal (never without goals)."""
        return self.goal_input == "relative" and self.goals != "none"

    @property
    def evaluated_as(self) -> TrainConfig:
        """The configuration whose evaluation this one's is. A policy without goals started from a
        test set's initial states runs the very episodes of its demo-source evaluation, since a goal
        source gives goals alone (``gym.make`` builds the same env): a learned source's evaluation
        with ``--learned-starts test-set`` is that one, run once, and each source's rows read it."""
        if self.goals == "none" and self.goal_source != "demo" and self.learned_starts == "test-set":
            demo = replace(self, goal_source="demo", learned_starts="fresh")
            if demo.uses_test_set:  # not so with --select nll in the training region (the validation demos)
                return demo
        return self

    def in_regions(self) -> list[TrainConfig]:
        """One configuration per region of ``--eval-placements``: what each evaluation runs and is named by."""
        return [replace(self, eval_placements=name) for name in self.eval_placements.split(",")]

    @property
    def eval_region(self) -> str:
        """The region of a configuration that names one (:meth:`in_regions` gives those of one that names several)."""
        if "," in self.eval_placements:
            raise ValueError(f"--eval-placements: expected one region here, got {self.eval_placements!r}")
        return self.eval_placements

    @property
    def eval_test_dataset(self) -> str:
        """The test set of the evaluation's region."""
        return region_test_dataset(self.test_dataset, self.eval_region)

    @property
    def uses_test_set(self) -> bool:
        """Whether the evaluation runs on its region's test set: demo goals (or none, from demo
        placements) after selection by rollouts, which has seen the validation demos, or in a region
        other than the training one, which the validation demos are not from; learned goals from its
        initial states (``--learned-starts test-set``)."""
        if self.goal_source != "demo":
            return self.learned_starts == "test-set"
        return self.select == "rollouts" or self.eval_region != TRAIN


def parser_for(cls, description: str = "", exclude: tuple[str, ...] = (), **defaults) -> argparse.ArgumentParser:
    """An argparse parser with one flag per field of the dataclass ``cls`` (``defaults`` override
    the dataclass's own, ``exclude`` leaves fields out)."""
    # no abbreviations: compare.py --seed would otherwise be taken for --seeds
    parser = argparse.ArgumentParser(description=description, formatter_class=argparse.RawDescriptionHelpFormatter,
                                     allow_abbrev=False)
    add_fields(parser, cls, exclude, **defaults)
    return parser


def add_fields(parser: argparse.ArgumentParser, cls, exclude: tuple[str, ...] = (), **defaults) -> None:
    for f in fields(cls):
        if f.name in exclude:
            continue
        default = defaults.get(f.name, f.default if f.default is not MISSING else None)
        kind = {"str": str, "int": int, "float": float, "bool": bool}[f.type]  # annotations are strings here
        if kind is bool:
            parser.add_argument(flag(f.name), dest=f.name, action=argparse.BooleanOptionalAction, default=default,
                                help=f.metadata.get("help", ""))
        else:
            optional = {"nargs": "?", "const": f.metadata["const"]} if f.metadata.get("const") is not None else {}
            parser.add_argument(flag(f.name), dest=f.name, type=kind, default=default, **optional,
                                help=f"{f.metadata.get('help', '')} (default: {default})")


def build(cls, values: dict, parser: argparse.ArgumentParser):
    """``cls(**values)`` of the fields ``cls`` has; a validation error becomes the parser's error
    (one line naming the flag, exit code 2)."""
    try:
        return cls(**{f.name: values[f.name] for f in fields(cls) if f.name in values})
    except ValueError as exc:
        parser.error(str(exc))


def parse_config(cls, argv: list[str] | None = None, description: str = "", **defaults):
    """Parse ``argv`` into a validated ``cls``."""
    parser = parser_for(cls, description, **defaults)
    return build(cls, vars(parser.parse_args(argv)), parser)
