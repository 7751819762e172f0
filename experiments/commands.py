"""The experiments' ``ad`` commands, as ``ad_arch.commands`` entry points (see pyproject.toml).

Each is a light :class:`ad_arch.cli.Command`: ``ad --help`` imports this module only. The code of
a command (the training, the teaching session, the figures, the demos) is imported when it is
the command run, after checking the extras it needs, so that a missing one is named in one line.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable
from pathlib import Path

from ad_arch.cli import Command, add_json_argument, print_json, progress, registering, whole_number
from ad_arch.cli.failure import FAILED, OK
from ad_arch.extras import require

Handler = Callable[[argparse.Namespace], int]


def _train_arguments(parser: argparse.ArgumentParser) -> None:
    require("mujoco", "`ad train`")
    from experiments.training.cli import add_train_arguments

    registering(add_train_arguments, "train")(parser)


def _figures_arguments(parser: argparse.ArgumentParser) -> None:
    require("matplotlib", "`ad figures`")
    require("mujoco", "`ad figures`")
    from experiments.figures import add_figures_arguments

    registering(add_figures_arguments, "figures")(parser)


def _approach_demo_arguments(parser: argparse.ArgumentParser) -> None:
    require("matplotlib", "`ad approach-demo` (its figure)")
    require("mujoco", "`ad approach-demo`")
    from experiments.training.demo import add_approach_demo_arguments

    registering(add_approach_demo_arguments, "approach-demo")(parser)


def _teach_arguments(parser: argparse.ArgumentParser) -> None:
    from experiments.teaching import add_teach_arguments

    registering(add_teach_arguments, "teach")(parser)


def _refinement_figures_arguments(parser: argparse.ArgumentParser) -> None:
    require("matplotlib", "`ad refinement-figures`")
    from experiments.refinement_figures import add_refinement_figures_arguments

    registering(add_refinement_figures_arguments, "refinement-figures")(parser)


def _needing(modules: tuple[str, ...], what: str, handler: Handler) -> Handler:
    """``handler``, after checking that the optional ``modules`` are installed."""
    def checked(args: argparse.Namespace) -> int:
        for module in modules:
            require(module, what)
        return handler(args)
    return checked


def cmd_demo_protocol(args: argparse.Namespace) -> int:
    from experiments.demo import run_protocol_demo

    result = run_protocol_demo(target=args.target, say=progress(args.json))
    if args.json:
        print_json({"demo": "protocol", "ok": result.ok, "target": result.target, "result": result.final.state,
                    "detail": result.final.detail, "error": result.final.error, "reports": result.reports,
                    "seconds": result.seconds})
    return OK if result.ok else FAILED


def cmd_demo_approach(args: argparse.Namespace) -> int:
    from experiments.demo import demo_compose_file, run_main_demo
    from experiments.plots import writable_png

    writable_png(args.out)

    if args.secure:
        require("cryptography", "`ad demo approach --secure`")
    say = progress(args.json)
    demo = run_main_demo(compose_file=demo_compose_file(args.file, say), out=args.out, timeout=args.timeout,
                         secure=args.secure, say=say)
    if args.json:
        print_json({"demo": "approach", "ok": demo.reached, "secure": args.secure, **demo.summary()})
    return OK if demo.reached else FAILED


def _demo_arguments(parser: argparse.ArgumentParser) -> None:
    demos = parser.add_subparsers(dest="demo", required=True)
    p = demos.add_parser("protocol", help="the skill protocol without a robot: router, ticker and tally")
    p.add_argument("--target", type=whole_number(1), default=10, help="the count tally waits for (default 10)")
    add_json_argument(p, "demo, ok, target, result (tally's final state), detail, error, reports, seconds")
    p.set_defaults(handler=cmd_demo_protocol)
    from experiments.composition_demo import add_demo_arguments

    add_demo_arguments(demos)
    for name in ("fusion", "sequence", "reflex"):
        demo = demos.choices[name]
        demo.set_defaults(handler=_needing(("mujoco",), f"`ad demo {name}`", demo.get_default("handler")))
    p = demos.add_parser("approach", help="the main job: compose.yaml's system, then the learned visual approach")
    p.add_argument("-f", "--file", type=Path, default=None,
                   help="compose file (default: compose.yaml here, else the installed package's, "
                        "written out to .ad/demo-approach/project/)")
    p.add_argument("--out", type=Path, default=Path("out/approach.png"), help="trajectory figure (Fig. 14)")
    p.add_argument("--timeout", type=float, default=120.0, help="seconds before the approach gives up")
    p.add_argument("--secure", action="store_true",
                   help="with compose.secure.yaml over it: TLS, client certificates, passwords, access control")
    add_json_argument(p, "demo, ok, secure, reached, state, detail, final_distance and goal_distance (m), "
                         "sim_seconds, wall_seconds, figure")
    p.set_defaults(handler=_needing(("mujoco", "cv2", "matplotlib"), "`ad demo approach`", cmd_demo_approach))


TRAIN = Command("train", "learn watch or orientation through the real pipeline (lockstep simulator)",
                _train_arguments)
FIGURES = Command("figures", "write the paper's Figs. 12-14 from real runs", _figures_arguments)
APPROACH_DEMO = Command("approach-demo", "approach the target on the running system (Fig. 14)",
                        _approach_demo_arguments)
TEACH = Command("teach", "demonstrate and refine a refined skill with a teacher (Kaiser & Dillmann 1997)",
                _teach_arguments)
REFINEMENT_FIGURES = Command("refinement-figures", "Fig. 11 and Table 1 of Kaiser & Dillmann 1997 as PNG",
                             _refinement_figures_arguments)
DEMO = Command("demo", "demonstrations, each a whole system of real processes (protocol, approach, ...)",
               _demo_arguments)
