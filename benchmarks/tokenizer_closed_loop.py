"""Closed loop: success of the scripted expert with raw actions vs actions passed through the tokenizer.

Both runs use the same episode seeds of ``--split`` (default test: unseen object positions).

Usage:
    MUJOCO_GL=egl python benchmarks/tokenizer_closed_loop.py --tokenizer runs/tokenizer/small \\
        --tasks reach push drawer-open button-press --episodes 5 [--split test] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import os
import sys

os.environ.setdefault("MUJOCO_GL", "egl")

import torch  # noqa: E402

from gea_agent.tokenizer import ActionTokenizer  # noqa: E402
from gea_agent.tokenizer.evaluate import closed_loop  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--tokenizer", required=True)
    parser.add_argument("--benchmark", default="metaworld")
    parser.add_argument("--tasks", nargs="+", required=True)
    parser.add_argument("--episodes", type=int, default=5)
    parser.add_argument("--split", default="test")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--render-size", type=int, default=32)
    parser.add_argument("--expert", default="expert",
                        help="as gea-collect's: 'expert' (the scripted one) or module:callable")
    parser.add_argument("--json")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    tokenizer = ActionTokenizer.load(args.tokenizer)
    result = closed_loop(tokenizer, args.benchmark, args.tasks, args.episodes, args.split, args.seed,
                         args.render_size, log=lambda m: print(m, flush=True), expert=args.expert)
    for mode in ("raw", "tokenized"):
        r = result[mode]
        print(f"{mode:>9}: success {r['success_rate']:.3f} over {r['episodes']} episodes, "
              f"mean length {r['mean_steps']:.1f} steps")
    if args.json:
        with open(args.json, "w") as handle:
            json.dump(result, handle, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
