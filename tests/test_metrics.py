"""How each benchmark's score is computed, with hand-computed values; the CIs beside the scores.

Atari (``abs_human``): ``|mean return - random| / (human - random)`` per game, averaged over games.
Procgen (``minmax``): ``(mean return - random) / (reference - random)`` per game, averaged.
Success benchmarks: the success rate per task, averaged. CIs resample episodes within each task.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from gea_envs import load_benchmarks
from gea_envs.benchmarks import BenchmarkConfig, BenchmarksFile, parse_benchmarks
from leaderboard.metrics import (
    TaskValues,
    _bootstrap_numpy,
    _bootstrap_rliable,
    benchmark_scores,
    bootstrap_aggregates,
    normalized_score,
    task_values,
)
from leaderboard.results import EpisodeRecord

GAMES_YAML = """
version: 1
benchmarks:
  games:
    name: Games
    entry_point: fixture_envs:FixtureEnv
    extra: dev
    category: Video Games
    generalisation: levels
    render_size: 8
    episodes: 1
    score: normalized
    normalizer: {kind}
    splits: {{test: [0, 10]}}
    tasks:
      pong: {{random: -20.0, reference: 20.0}}
      maze: {{random: 2.0, reference: 12.0}}
"""


def games(kind: str) -> BenchmarksFile:
    return parse_benchmarks(GAMES_YAML.format(kind=kind), Path("games.yaml"))


def returns(benchmarks: BenchmarksFile, benchmark: str, task: str, values: list[float | None]) -> list[EpisodeRecord]:
    """Episode records with these returns, as the runner records them; ``None`` is an error."""
    bench = benchmarks.benchmark(benchmark)
    return [EpisodeRecord(benchmark, task, "test", i, seed=i, status="ok", episode_return=v,
                          normalized_score=normalized_score(bench, task, False, v)) if v is not None
            else EpisodeRecord(benchmark, task, "test", i, seed=i, status="error", error="boom")
            for i, v in enumerate(values)]


def successes(task: str, outcomes: list[bool], benchmark: str = "babyai") -> list[EpisodeRecord]:
    return [EpisodeRecord(benchmark, task, "test", i, seed=i, status="ok", success=s, normalized_score=float(s))
            for i, s in enumerate(outcomes)]


def only(records: list[EpisodeRecord], benchmarks: BenchmarksFile):
    (score,) = benchmark_scores(records, benchmarks)
    return score


# -- Atari: the game's mean return is normalised, with |.| ---------------------------------------
def test_atari_normalises_each_games_mean_return_not_each_episode():
    # pong: random -20, human 20. Returns -30, -30, 30: mean -10, |(-10) - (-20)| / 40 = 25%.
    # Per-episode |.| would give (25 + 25 + 125) / 3 = 58.3%.
    score = only(returns(games("abs_human"), "games", "pong", [-30.0, -30.0, 30.0]), games("abs_human"))
    assert score.tasks[0].score == pytest.approx(25.0)
    assert score.score == pytest.approx(25.0)


def test_atari_benchmark_score_is_the_mean_of_the_game_scores():
    # pong: mean of (-30, -10) is -20 = random: 0%. maze (random 2, human 12): mean of (0, 4) is 2: 0%;
    # mean of (0, 4, 26) is 10: 80%. Benchmark: (0 + 80) / 2 = 40%. Per episode |.|: pong 25, maze 60.
    atari = games("abs_human")
    records = returns(atari, "games", "pong", [-30.0, -10.0]) + returns(atari, "games", "maze", [0.0, 4.0, 26.0])
    score = only(records, atari)
    assert {t.task: t.score for t in score.tasks} == pytest.approx({"pong": 0.0, "maze": 80.0})
    assert score.score == pytest.approx(40.0)


def test_a_random_policy_scores_zero_on_breakout_not_six_percent_an_episode():
    # Breakout's references (benchmarks.yaml): random 1.7, human 30.5. Two 0-point and two 3.4-point
    # episodes average 1.7: 0%. Normalised one by one, each 0-point episode scored 1.7 / 28.8 = 5.9%.
    breakout = load_benchmarks().benchmark("atari").task("Breakout")
    assert (breakout.random_score, breakout.reference_score) == (1.7, 30.5)
    score = only(returns(load_benchmarks(), "atari", "Breakout", [0.0, 0.0, 3.4, 3.4]), load_benchmarks())
    assert score.score == pytest.approx(0.0, abs=1e-9)


def test_an_error_counts_as_a_random_level_return():
    # pong: returns 20, -30 and an error (counted as -20): mean -10, |-10 + 20| / 40 = 25%
    # (per episode: (100 + 25 + 0) / 3 = 41.7%).
    score = only(returns(games("abs_human"), "games", "pong", [20.0, -30.0, None]), games("abs_human"))
    assert score.score == pytest.approx(25.0)
    assert score.errors == 1 and score.episodes == 3


def test_atari_ci_resamples_episodes_within_a_game_before_normalising():
    # pong returns alternate -30 and -10 (10 episodes): mean -20, score 0. A resample with k
    # episodes at -30 (k ~ Binomial(10, 1/2)) has mean -10 - 2k and scores |10 - 2k| * 2.5:
    # P(score = 0) = 0.246, so the 2.5th percentile is 0; P(score <= 10) = 0.891 and
    # P(score <= 15) = 0.979, so the 97.5th percentile is 15 (20 allows for sampling noise).
    # Normalising each episode first would give 25 for every episode and the CI [25, 25].
    score = only(returns(games("abs_human"), "games", "pong", [-30.0, -10.0] * 5), games("abs_human"))
    assert score.score == pytest.approx(0.0)
    low, high = score.mean_ci
    assert low == pytest.approx(0.0)
    assert 15.0 <= high <= 20.0


# -- Procgen: min-max of the game's mean return -----------------------------------------------
def test_procgen_min_max_normalises_each_games_mean_return():
    # coinrun (benchmarks.yaml): random 5, PPO expert 10. Returns 10, 0, 10, 10: mean 7.5: 50%.
    coinrun = load_benchmarks().benchmark("procgen").task("coinrun")
    assert (coinrun.random_score, coinrun.reference_score) == (5.0, 10.0)
    procgen = load_benchmarks()
    score = only(returns(procgen, "procgen", "coinrun", [10.0, 0.0, 10.0, 10.0]), procgen)
    assert score.score == pytest.approx(50.0)
    # Below random stays negative (no |.|): pong mean -30 -> (-30 + 20) / 40 = -25%.
    minmax = games("minmax")
    assert only(returns(minmax, "games", "pong", [-30.0, -30.0]), minmax).score == pytest.approx(-25.0)


def test_procgen_error_counts_as_the_random_return():
    # coinrun returns 10, 10 and an error (counted as 5): mean 8.333: (8.333 - 5) / 5 = 66.7%.
    score = only(returns(load_benchmarks(), "procgen", "coinrun", [10.0, 10.0, None]), load_benchmarks())
    assert score.score == pytest.approx(200 / 3)


@pytest.mark.parametrize("kind, episode_return, expected", [
    ("minmax", 0.0, 0.5), ("minmax", -30.0, -0.25), ("abs_human", -30.0, -0.25), ("abs_human", 20.0, 1.0),
])
def test_the_recorded_episode_score_is_the_signed_linear_normalisation(kind, episode_return, expected):
    bench: BenchmarkConfig = games(kind).benchmark("games")
    assert normalized_score(bench, "pong", success=False, episode_return=episode_return) == pytest.approx(expected)


# -- success benchmarks and results files from other benchmarks files --------------------------
def test_success_benchmark_is_the_mean_of_task_success_rates():
    # GoToRedBall 3/4 = 75%, Pickup 1/5 (one episode an error) = 20%: (75 + 20) / 2 = 47.5%.
    records = successes("GoToRedBall", [True, True, True, False]) + successes("Pickup", [True, False, False, False])
    records.append(EpisodeRecord("babyai", "Pickup", "test", 4, seed=4, status="error", error="boom"))
    score = only(records, load_benchmarks())
    assert score.score == pytest.approx(47.5)
    assert score.errors == 1 and score.episodes == 9


def test_a_benchmark_the_file_does_not_declare_is_scored_from_the_recorded_scores():
    records = [EpisodeRecord("gone", "t", "test", i, seed=i, status="ok", normalized_score=v)
               for i, v in enumerate([0.5, 1.0])]
    assert only(records, load_benchmarks()).score == pytest.approx(75.0)


# -- the CIs describe the score beside them ----------------------------------------------------
def test_the_ci_of_tasks_with_unequal_episode_counts_uses_every_episode():
    # GoToRedBall: 2 episodes, both successes (100%, and so is every resample). Pickup: 100 episodes,
    # the first two successes, 50 in all (50%). Score (100 + 50) / 2 = 75. Pickup's resampled rate
    # has sd sqrt(0.25 / 100) = 5 points, the benchmark's 2.5, so the 95% CI is 75 -/+ 1.96 * 2.5 =
    # [70.1, 79.9]. Cut to the smallest count (2 episodes), both tasks were 100%: a CI of [100, 100].
    records = successes("GoToRedBall", [True, True]) + successes("Pickup", [True, True] + [False] * 50 + [True] * 48)
    score = only(records, load_benchmarks())
    assert score.score == pytest.approx(75.0)
    low, high = score.mean_ci
    assert low == pytest.approx(70.1, abs=1.0) and high == pytest.approx(79.9, abs=1.0)


def test_the_ci_point_is_the_reported_score():
    # GoToRedBall 3/4 = 75%, Pickup 1/5 = 20% (one error): 47.5%, beside a CI from all 9 episodes.
    benchmarks = load_benchmarks()
    records = successes("GoToRedBall", [True, True, True, False]) + successes("Pickup", [True, False, False, False])
    records.append(EpisodeRecord("babyai", "Pickup", "test", 4, seed=4, status="error", error="boom"))
    score = only(records, benchmarks)
    bench = benchmarks.benchmark("babyai")
    values = [task_values(bench, task, [r for r in records if r.task == task]) for task in ("GoToRedBall", "Pickup")]
    assert [len(v.values) for v in values] == [4, 5]
    point, (low, high) = bootstrap_aggregates(values)["mean"]
    assert point == pytest.approx(47.5) and score.score == pytest.approx(47.5)
    assert score.mean_ci == pytest.approx((low, high))
    assert low < 47.5 < high


def test_the_iqm_is_the_interquartile_mean_of_the_task_scores():
    # Four tasks of 10 episodes with 0, 1, 5 and 10 successes: 0, 10, 50, 100%. The IQM drops the
    # lowest and the highest task: (10 + 50) / 2 = 30; the mean is 40.
    from rliable import metrics as rly_metrics

    records = []
    for task, wins in (("GoToRedBall", 0), ("Pickup", 1), ("OpenDoorColor", 5), ("PickupLoc", 10)):
        records += successes(task, [i < wins for i in range(10)])
    score = only(records, load_benchmarks())
    assert score.score == pytest.approx(40.0)
    assert score.iqm == pytest.approx(30.0) == rly_metrics.aggregate_iqm(np.array([[0.0, 10.0, 50.0, 100.0]]))
    assert score.iqm_ci[0] <= 30.0 <= score.iqm_ci[1]


@pytest.mark.parametrize("absolute", [False, True])
def test_the_numpy_bootstrap_for_unequal_counts_agrees_with_rliable(absolute):
    # On equal counts both resample episodes within tasks; they differ only in their random draws.
    rng = np.random.default_rng(3)
    tasks = [TaskValues(rng.normal(5.0 + shift, 3.0, size=20), low=5.0, high=10.0, absolute=absolute)
             for shift in (-2.0, 0.0, 1.0, 4.0)]
    ours, theirs = _bootstrap_numpy(tasks, 2000, seed=0), _bootstrap_rliable(tasks, 2000, seed=0)
    width = theirs[1] - theirs[0]
    assert np.all(width > 5.0)
    np.testing.assert_allclose(ours, theirs, atol=0.1 * width.max())


def test_no_ci_while_a_task_has_a_single_episode():
    score = only(successes("GoToRedBall", [True]) + successes("Pickup", [True, False]), load_benchmarks())
    assert score.score == pytest.approx(75.0) and score.mean_ci is None and score.iqm_ci is None


def test_each_task_has_a_bootstrap_ci_of_its_own_score():
    # Pickup: 100 episodes, 50 successes: sd sqrt(0.25 / 100) = 5 points, so 50 -/+ 1.96 * 5 = [40.2, 59.8].
    # GoToRedBall: 4 of 4, every resample 100%: [100, 100]. GoToObj: one episode, no CI.
    records = (successes("Pickup", [True, False] * 50) + successes("GoToRedBall", [True] * 4)
               + successes("GoToObj", [False]))
    tasks = {t.task: t for t in only(records, load_benchmarks()).tasks}
    low, high = tasks["Pickup"].ci
    assert low == pytest.approx(40.2, abs=1.5) and high == pytest.approx(59.8, abs=1.5)
    assert tasks["GoToRedBall"].ci == (100.0, 100.0)
    assert tasks["GoToObj"].ci is None


def test_a_task_ci_follows_the_benchmarks_scoring_rule():
    # pong (random -20, reference 20), abs_human: returns 0 and 20 alternate, mean 10 -> |10 + 20| / 40 = 75%.
    benchmarks = games("abs_human")
    (pong,) = only(returns(benchmarks, "games", "pong", [0.0, 20.0] * 20), benchmarks).tasks
    assert pong.score == pytest.approx(75.0)
    low, high = pong.ci
    assert 60.0 < low < 75.0 < high < 90.0


@pytest.mark.parametrize("tasks", range(1, 10))
def test_the_iqm_is_rliables_for_any_number_of_tasks(tasks):
    from rliable import metrics as rly_metrics

    rates = np.random.default_rng(tasks).random(tasks)
    point = bootstrap_aggregates([TaskValues(np.array([r])) for r in rates])["iqm"][0]
    assert point == pytest.approx(rly_metrics.aggregate_iqm(100 * rates[None]))


def test_a_task_whose_reference_equals_its_random_score_is_rejected_at_load():
    from gea_envs.benchmarks import BenchmarksConfigError

    text = GAMES_YAML.format(kind="minmax").replace("maze: {random: 2.0, reference: 12.0}",
                                                    "maze: {random: 2.0, reference: 2.0}")
    with pytest.raises(BenchmarksConfigError,
                       match=r"games.yaml: benchmarks.games.tasks.maze: 'reference' equals 'random' \(2\)"):
        parse_benchmarks(text, Path("games.yaml"))


def test_the_paired_difference_resamples_the_same_episodes_of_both_runs():
    """A solves every episode B solves and one more: every paired resample has A - B >= 0, while
    resampling the runs separately would put a large part of the interval below 0."""
    from leaderboard.paired import paired_differences

    benchmarks = load_benchmarks()
    a = successes("GoToObj", [True, True, False, True]) + successes("GoToRedBall", [False, True])
    b = (successes("GoToObj", [True, False, False, True]) + successes("GoToRedBall", [False, True])
         + successes("Pickup", [True]))
    (result,) = paired_differences(a, b, benchmarks, reps=2000)
    assert result.tasks == {"GoToObj": pytest.approx(25.0), "GoToRedBall": pytest.approx(0.0)}  # Pickup: A has none
    assert result.difference == pytest.approx(12.5) and result.episodes == 6
    assert result.ci[0] >= 0.0 and 12.5 < result.ci[1] <= 50.0  # 50: GoToObj's differing episode drawn 4 times
    (only,) = paired_differences(a, b, benchmarks, tasks={"GoToObj"}, reps=200)
    assert list(only.tasks) == ["GoToObj"] and only.difference == pytest.approx(25.0)


def test_the_paired_difference_scores_normalised_benchmarks_by_their_rule():
    """Procgen-style min-max: the difference of the task scores of the mean returns."""
    from leaderboard.paired import paired_differences

    benchmarks = games("minmax")
    a, b = returns(benchmarks, "games", "maze", [12.0, 2.0]), returns(benchmarks, "games", "maze", [2.0, 2.0])
    (result,) = paired_differences(a, b, benchmarks, reps=500)
    assert result.difference == pytest.approx(50.0)  # (7 - 2) / 10 - 0


def test_the_paired_difference_refuses_episodes_with_other_seeds():
    from leaderboard.paired import paired_differences
    from leaderboard.results import ResultsFileError

    a, b = successes("GoToObj", [True, False]), successes("GoToObj", [True, False])
    b[1].seed = 7
    with pytest.raises(ResultsFileError, match="episode 1 has seed 1 in one run and 7 in the other"):
        paired_differences(a, b, load_benchmarks())
    with pytest.raises(ResultsFileError, match="no task in common"):
        paired_differences(a, successes("Pickup", [True]), load_benchmarks())


def test_gea_leaderboard_paired_prints_the_difference_of_two_run_directories(tmp_path, capsys):
    from leaderboard.cli import main

    for name, outcomes in (("a", [True, True]), ("b", [True, False])):
        (tmp_path / name).mkdir()
        lines = "".join(record.to_json() + "\n" for record in successes("GoToObj", outcomes))
        (tmp_path / name / "episodes.jsonl").write_text(lines)
    assert main(["paired", str(tmp_path / "a"), str(tmp_path / "b"), "--reps", "100"]) == 0
    assert "**babyai** (1 tasks, 2 paired episodes): **+50.0 [" in capsys.readouterr().out
    assert main(["paired", str(tmp_path / "a"), str(tmp_path / "missing")]) == 2
    assert "missing: no such run directory" in capsys.readouterr().err
