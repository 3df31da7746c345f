# GEA Suite benchmarks: the single source of truth for benchmarks, tasks, splits, episode
# counts, time limits and the paper's reference numbers. Validated on load
# (`gea-leaderboard validate`); an error names the key path of the bad value.
#
# Per benchmark:
#   name          id prefix: gea/<name>-<task>-v0
#   entry_point   the domain's GEAEnv subclass (one module in gea_envs/domains/)
#   extra         the pip extra that installs its simulator
#   splits        disjoint simulator-seed ranges [start, stop) per split
#   episodes      test episodes per task in the paper's protocol
#   max_steps     Gymnasium TimeLimit; omitted = the simulator's own episode limit
#   paper         GEA's score in the paper's main table (tables/main.tex) and prior work there;
#                 per-task `paper:` values are the paper's appendix breakdown tables.
version: 1

benchmarks:
  babyai:
    name: BabyAI
    entry_point: gea_envs.domains.babyai:BabyAIEnv
    extra: babyai
    category: Navigation
    generalisation: instructions, grid state
    render_size: 128          # paper: 336x336 top-down renderings
    episodes: 100             # paper: 100 per level, 1700 in all
    splits:
      train: [0, 1073741824]
      test: [1073741824, 2147483648]
    paper:
      gea: 91.1
      num_tasks: "17*"
      prior_work:
        - {score: 93.2, method: Gato, kind: generalist, source: "Reed et al. 2022, TMLR, Table 8"}
    tasks:
      GoToRedBallGrey: {paper: 88.0}
      GoToRedBall: {paper: 97.0}
      GoToRedBallNoDists: {paper: 100.0}
      GoToObj: {paper: 100.0}
      GoToObjS4: {paper: 100.0}
      GoToLocalS8N7: {paper: 93.0}
      GoToRedBlueBall: {paper: 92.0}
      GoToDoor: {paper: 100.0}
      Open: {paper: 76.0}
      OpenRedDoor: {paper: 100.0}
      OpenDoorColor: {paper: 100.0}
      OpenDoorLoc: {paper: 80.0}
      OpenTwoDoors: {paper: 100.0}
      OpenRedBlueDoors: {paper: 100.0}
      Pickup: {paper: 41.0}
      PickupLoc: {paper: 88.0}
      PickupDist: {paper: 94.0}

  metaworld:
    name: MetaWorld
    entry_point: gea_envs.domains.metaworld:MetaWorldEnv
    extra: metaworld
    category: Manipulation
    generalisation: object positions
    render_size: 128          # paper: corner3 resized to the MLLM's input resolution
    episodes: 5               # paper: "5 episodes each" (its text also says 450 in all)
    max_steps: 500            # metaworld's max_path_length
    splits:
      train: [0, 1073741824]
      test: [1073741824, 2147483648]
    paper:
      gea: 94.7
      num_tasks: "45"
      prior_work:
        - {score: 84.0, method: MLLM+IL, kind: specialist, source: "Szot et al. 2024, Grounding MLLMs in actions"}
        - {score: 87.0, method: Gato, kind: generalist, source: "Reed et al. 2022, TMLR, Table 8"}
    tasks:
      assembly: {paper: 86.0}
      basketball: {paper: 100.0}
      button-press-topdown: {paper: 100.0}
      button-press-topdown-wall: {paper: 100.0}
      button-press: {paper: 100.0}
      button-press-wall: {paper: 92.0}
      coffee-button: {paper: 100.0}
      coffee-pull: {paper: 100.0}
      coffee-push: {paper: 100.0}
      dial-turn: {paper: 100.0}
      disassemble: {paper: 88.0}
      door-close: {paper: 100.0}
      door-open: {paper: 100.0}
      drawer-close: {paper: 100.0}
      drawer-open: {paper: 100.0}
      faucet-open: {paper: 100.0}
      faucet-close: {paper: 100.0}
      hammer: {paper: 100.0}
      handle-press-side: {paper: 100.0}
      handle-press: {paper: 100.0}
      handle-pull-side: {paper: 80.0}
      handle-pull: {paper: 100.0}
      lever-pull: {paper: 80.0}
      peg-insert-side: {paper: 100.0}
      peg-unplug-side: {paper: 98.0}
      pick-out-of-hole: {paper: 60.0}
      pick-place: {paper: 92.0}
      pick-place-wall: {paper: 82.0}
      plate-slide: {paper: 100.0}
      plate-slide-side: {paper: 96.0}
      plate-slide-back: {paper: 100.0}
      plate-slide-back-side: {paper: 100.0}
      push-back: {paper: 90.0}
      push: {paper: 100.0}
      push-wall: {paper: 100.0}
      reach: {paper: 60.0}
      reach-wall: {paper: 94.0}
      shelf-place: {paper: 98.0}
      soccer: {paper: 76.0}
      stick-push: {paper: 100.0}
      stick-pull: {paper: 98.0}
      sweep-into: {paper: 90.0}
      sweep: {paper: 100.0}
      window-open: {paper: 100.0}
      window-close: {paper: 100.0}

suites:
  smoke:
    description: a few tasks of each benchmark, small enough for a few minutes on 2 CPU cores
    split: test
    episodes: 2
    benchmarks:
      babyai: [GoToRedBall, OpenDoorColor, PickupLoc]
      metaworld: [reach, drawer-open, button-press]
  paper:
    description: the paper's evaluation protocol (episodes per task as declared per benchmark)
    split: test
    benchmarks:
      babyai: all
      metaworld: all
