"""Offline per-step accuracy: the paper's AndroidControl metric, for any UI-action dataset.

An agent is replayed step by step against recorded ground-truth trajectories (``gea-collect``
shards of ``miniwob``, or an AndroidControl export read by ``gea_api.datasets.androidcontrol``).
At step ``t`` it sees the recorded observation ``o_t`` and the episode's instruction (teacher
forcing: its own earlier mistakes do not change what it sees) and predicts one action, which is
correct when it matches the recorded ``a_t`` by the paper's rule (appendix "Evaluation Details"):

* the same verb (``tap``, ``type``, ``press``, ``scroll``, ``wait``, ``open``);
* ``tap``: within ``tolerance`` (5) patches horizontally *and* vertically;
* ``type`` / ``open``: one text contains the other (case and surrounding spaces ignored);
* ``press``: the same key; ``scroll``: the same direction (AndroidControl records no position);
* a prediction that does not parse is wrong.

The score is the share of correct steps over all steps (micro average, the paper's "percent of
the time the agent predicts the right action"); per task and macro averages are reported too,
and the share of episodes with every step correct.

``live=True`` (recorded ``miniwob`` data only) rebuilds the episode in the simulator from its
seed and drives it with the recorded actions, so the agent sees live observations and gets the
env handle: the privileged DOM expert can then be scored too (its accuracy should be 100%).
"""

from __future__ import annotations

import json
from collections import Counter, defaultdict
from collections.abc import Callable, Iterable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from gea_api.agents import AgentRef, make_agent
from gea_envs.core import EmbodimentSpec, InvalidActionError
from gea_envs.ui_actions import UIAction, UIActionGrammar, grammar_from_spec

DEFAULT_TOLERANCE = 5  # patches, the paper's AndroidControl rule
RESULT_FILE = "step_accuracy.json"
TABLE_FILE = "step_accuracy.md"


def _norm_text(text: str | None) -> str:
    return " ".join((text or "").split()).lower()


def compare_actions(predicted: UIAction, target: UIAction, tolerance: int = DEFAULT_TOLERANCE) -> str:
    """``"ok"`` when ``predicted`` counts as ``target``, else why not (``verb``, ``distance``,
    ``text``, ``key``, ``direction``)."""
    if predicted.verb != target.verb:
        return "verb"
    if predicted.verb == "tap":
        assert None not in (predicted.x, predicted.y, target.x, target.y)
        near = abs(predicted.x - target.x) <= tolerance and abs(predicted.y - target.y) <= tolerance  # type: ignore[operator]
        return "ok" if near else "distance"
    if predicted.verb in ("type", "open"):
        a, b = _norm_text(predicted.text), _norm_text(target.text)
        return "ok" if a and b and (a in b or b in a) else "text"
    if predicted.verb == "press":
        return "ok" if predicted.key == target.key else "key"
    if predicted.verb == "scroll":
        return "ok" if predicted.direction == target.direction else "direction"
    return "ok"


def judge_step(predicted: Any, target: str, grammar: UIActionGrammar, tolerance: int = DEFAULT_TOLERANCE) -> str:
    """:func:`compare_actions` on text actions; ``"unparsable"`` when the prediction is malformed."""
    try:
        guess = grammar.parse(predicted)
    except InvalidActionError:
        return "unparsable"
    return compare_actions(guess, grammar.parse(target), tolerance)


def action_matches(predicted: Any, target: str, grammar: UIActionGrammar | None = None,
                   tolerance: int = DEFAULT_TOLERANCE) -> bool:
    """Whether ``predicted`` (any agent output) counts as the ground-truth action ``target``."""
    return judge_step(predicted, target, grammar or UIActionGrammar(), tolerance) == "ok"


# -- scoring a dataset --------------------------------------------------------------------------
@dataclass
class EpisodeResult:
    dataset: str
    task: str
    episode: int
    steps: int
    correct: int
    outcomes: list[str]  # per step: "ok" or why not

    @property
    def all_correct(self) -> bool:
        return self.correct == self.steps


@dataclass
class TaskAccuracy:
    task: str
    episodes: int
    steps: int
    correct: int
    episodes_all_correct: int
    errors: dict[str, int] = field(default_factory=dict)

    @property
    def step_accuracy(self) -> float:
        return 100.0 * self.correct / self.steps if self.steps else 0.0

    @property
    def episode_accuracy(self) -> float:
        return 100.0 * self.episodes_all_correct / self.episodes if self.episodes else 0.0


@dataclass
class StepAccuracyReport:
    agent: str
    dataset: str
    tolerance: int
    live: bool
    tasks: list[TaskAccuracy]

    @property
    def steps(self) -> int:
        return sum(t.steps for t in self.tasks)

    @property
    def step_accuracy(self) -> float:
        """Correct steps over all steps (the paper's number)."""
        return 100.0 * sum(t.correct for t in self.tasks) / self.steps if self.steps else 0.0

    @property
    def macro_step_accuracy(self) -> float:
        return sum(t.step_accuracy for t in self.tasks) / len(self.tasks) if self.tasks else 0.0

    def to_dict(self) -> dict[str, Any]:
        return {
            "agent": self.agent, "dataset": self.dataset, "tolerance": self.tolerance, "live": self.live,
            "steps": self.steps, "step_accuracy": round(self.step_accuracy, 3),
            "macro_step_accuracy": round(self.macro_step_accuracy, 3),
            "tasks": [{**asdict(t), "step_accuracy": round(t.step_accuracy, 3),
                       "episode_accuracy": round(t.episode_accuracy, 3)} for t in self.tasks],
        }

    def to_markdown(self) -> str:
        lines = [f"Step accuracy of `{self.agent}` on `{self.dataset}` (tap within {self.tolerance} patches; "
                 f"{'live replay' if self.live else 'recorded frames'})", "",
                 "| task | episodes | steps | step acc. % | episodes all correct % | errors |",
                 "|---|---|---|---|---|---|"]
        for t in self.tasks:
            errors = ", ".join(f"{k} {v}" for k, v in sorted(t.errors.items())) or "-"
            lines.append(f"| {t.task} | {t.episodes} | {t.steps} | {t.step_accuracy:.1f} | {t.episode_accuracy:.1f} "
                         f"| {errors} |")
        lines.append(f"| **all (micro)** | {sum(t.episodes for t in self.tasks)} | {self.steps} | "
                     f"**{self.step_accuracy:.1f}** | | |")
        lines.append(f"| all (macro over tasks) | | | {self.macro_step_accuracy:.1f} | | |")
        return "\n".join(lines) + "\n"

    def write(self, out_dir: Path) -> dict[str, Path]:
        out_dir.mkdir(parents=True, exist_ok=True)
        paths = {"json": out_dir / RESULT_FILE, "markdown": out_dir / TABLE_FILE}
        paths["json"].write_text(json.dumps(self.to_dict(), indent=1))
        paths["markdown"].write_text(self.to_markdown())
        return paths


def summarise(agent: str, dataset: str, results: Iterable[EpisodeResult], tolerance: int,
              live: bool) -> StepAccuracyReport:
    per_task: dict[str, list[EpisodeResult]] = defaultdict(list)
    for result in results:
        per_task[result.task].append(result)
    tasks = []
    for task, group in per_task.items():
        errors = Counter(o for r in group for o in r.outcomes if o != "ok")
        tasks.append(TaskAccuracy(task=task, episodes=len(group), steps=sum(r.steps for r in group),
                                  correct=sum(r.correct for r in group),
                                  episodes_all_correct=sum(r.all_correct for r in group), errors=dict(errors)))
    return StepAccuracyReport(agent, dataset, tolerance, live, tasks)


def score_episode(agent: Any, episode: Any, grammar: UIActionGrammar, tolerance: int = DEFAULT_TOLERANCE,
                  env: Any = None, slot: int = 0) -> EpisodeResult:
    """Replay ``agent`` along ``episode`` (an :class:`~gea_api.datasets.episode.Episode` of text actions).

    Without ``env`` the agent sees the recorded frames; with ``env`` (already reset to the
    episode's seed, returning ``first_obs``) it sees the live observations while the env follows
    the recorded actions. ``env`` is then a ``(env, first_obs)`` pair.
    """
    live_env, obs = env if env is not None else (None, None)
    seed = episode.seed if episode.seed is not None else episode.episode
    agent.reset(slot, episode.spec, live_env, seed)
    outcomes = []
    for t, target in enumerate(episode.actions):
        if live_env is None:
            obs = {"rgb": episode.frames[t], "instruction": episode.instruction}
        predicted = agent.act([obs], [slot])[0]
        outcomes.append(judge_step(predicted, target, grammar, tolerance))
        if live_env is not None and t + 1 < len(episode.actions):
            obs, _, terminated, truncated, _ = live_env.step(target)
            if terminated or truncated:  # the replay diverged from the recording: the rest is unscored
                outcomes.extend(["diverged"] * (len(episode.actions) - t - 1))
                break
    correct = sum(o == "ok" for o in outcomes)
    return EpisodeResult(episode.dataset, episode.task, episode.episode, len(outcomes), correct, outcomes)


def open_dataset(path: str | Path, layout: str = "auto") -> Any:
    """The episode source of ``path``: a ``gea-collect`` directory or an AndroidControl export."""
    from gea_api.datasets.androidcontrol import AndroidControlSource, is_androidcontrol

    if layout == "androidcontrol" or (layout == "auto" and is_androidcontrol(path)):
        return AndroidControlSource(path)
    from gea_api.datasets.loader import open_source

    return open_source(path, layout="gea" if layout == "auto" else layout)


def evaluate(agent_spec: str | AgentRef, dataset: str | Path, *, tolerance: int = DEFAULT_TOLERANCE, live: bool = False,
             max_episodes: int | None = None, layout: str = "auto",
             on_episode: Callable[[EpisodeResult], None] | None = None) -> StepAccuracyReport:
    """Step accuracy of the agent named ``agent_spec`` (``gea_api.agents``, or resolved with its
    options) on ``dataset``; ``max_episodes`` caps the episodes per task (first ones in dataset order)."""
    source = open_dataset(dataset, layout)
    agent = agent_spec.build() if isinstance(agent_spec, AgentRef) else make_agent(agent_spec)
    agent_spec = agent_spec.spec if isinstance(agent_spec, AgentRef) else agent_spec
    split = getattr(source, "manifest", {}).get("split", "test")
    envs: dict[str, Any] = {}
    grammars: dict[str, UIActionGrammar] = {}
    counts: Counter[str] = Counter()
    results = []
    try:
        for index, ref in enumerate(source.refs):
            if max_episodes is not None and counts[ref.task] >= max_episodes:
                continue
            counts[ref.task] += 1
            episode = source.read(index)
            grammar = grammars.setdefault(ref.task, grammar_from_spec(episode.spec))
            env = _live_env(envs, episode, split) if live else None
            result = score_episode(agent, episode, grammar, tolerance, env=env)
            results.append(result)
            if on_episode is not None:
                on_episode(result)
    finally:
        for live_env in envs.values():
            live_env.close()
    return summarise(agent_spec, str(dataset), results, tolerance, live)


def _live_env(envs: dict[str, Any], episode: Any, split: str) -> tuple[Any, dict[str, Any]]:
    import gymnasium as gym

    import gea_envs

    spec: EmbodimentSpec = episode.spec
    if episode.seed is None:
        raise ValueError(f"{episode.source}: live replay needs recorded seeds (gea-collect data), not {spec.benchmark}")
    if spec.task not in envs:
        for old in envs.values():  # one browser at a time
            old.close()
        envs.clear()
        size = tuple(episode.frames.shape[1:3])
        envs[spec.task] = gym.make(gea_envs.env_id(spec.benchmark, spec.task), split=split, render_size=size)
    env = envs[spec.task]
    obs, info = env.reset(seed=episode.seed)
    if episode.sim_seed is not None and info.get("sim_seed") != episode.sim_seed:
        raise ValueError(f"{spec.task} episode {episode.episode}: sim seed {info.get('sim_seed')} on replay, "
                         f"{episode.sim_seed} recorded (another split?)")
    return env, obs
