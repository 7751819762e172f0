"""The `ad` command line: every command is listed, and the light ones stay light."""

import ast
import subprocess
import sys
from importlib.metadata import entry_points

from ad_arch.cli import COMMANDS_GROUP, build_parser
from ad_arch.cli.core import CORE_NAMES
from ad_arch.cli.program import all_commands
from ad_arch.testing import ad_command

# Some of what this distribution's pyproject.toml declares (a reinstall picks up a change).
PLUGIN_NAMES = {"sim", "sim-snapshot", "train", "figures", "approach-demo", "teach", "refinement-figures", "demo"}
HEAVY_MODULES = ("mujoco", "cv2", "matplotlib", "cryptography", "ad_arch.launcher.commands", "experiments.training",
                 "experiments.teaching", "simulator.world", "simulator.cli", "skills", "pytest")


def subcommands(parser) -> set[str]:
    action = next(a for a in parser._actions if a.dest == "command")
    return set(action.choices)


def run_ad(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(ad_command(*args), capture_output=True, text=True, timeout=60)


def test_the_plugins_of_this_distribution_are_its_entry_points():
    assert {entry.name for entry in entry_points(group=COMMANDS_GROUP)} >= PLUGIN_NAMES
    assert subcommands(build_parser()) == CORE_NAMES | {e.name for e in entry_points(group=COMMANDS_GROUP)}
    assert subcommands(build_parser("alive", plugins=False)) == CORE_NAMES


def test_ad_help_lists_every_command_on_one_line_each():
    result = run_ad("--help")
    assert result.returncode == 0, result.stderr
    lines = [line.split(maxsplit=1) for line in result.stdout.splitlines() if line.startswith("    ")]
    listed = {words[0]: words[1] if len(words) > 1 else "" for words in lines}
    assert len(lines) == len(listed)  # each command once
    commands = all_commands()
    declared = {e.name for e in entry_points(group=COMMANDS_GROUP)}
    assert set(listed) == {c.name for c in commands} == CORE_NAMES | declared
    for command in commands:
        assert listed[command.name] == command.help  # its help on the same line, whole


def test_listing_the_commands_imports_none_of_their_code():
    code = ("import sys; from ad_arch.cli import build_parser; build_parser().format_help(); "
            f"print(sorted(m for m in {HEAVY_MODULES!r} if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"


def test_healthcheck_commands_read_no_entry_points_and_import_nothing_heavy():
    # `ad alive` / `ad ping` run every second per service under compose: they must start fast.
    code = ("import sys, importlib.metadata as md\n"
            "everything = md.entry_points\n"
            "def guarded(**selection):\n"
            "    assert not selection.get('group', '').startswith('ad_arch'), selection\n"
            "    return everything(**selection)\n"
            "md.entry_points = guarded\n"
            "import ad_arch.cli.command as command; command.entry_points = guarded\n"
            "import ad_arch.registry as registry; registry.entry_points = guarded\n"
            "from ad_arch.cli.program import parser_for\n"
            "for argv in (['alive', 'sim'], ['ping'], ['-v', 'alive', 'skills/ticker']):\n"
            "    parser_for(argv).parse_args(argv)\n"
            f"print(sorted(m for m in {(*HEAVY_MODULES, 'simulator', 'experiments')!r} if m in sys.modules))")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == "[]"


def test_a_skill_loads_alone_and_a_requester_check_loads_only_the_requester():
    code = ("import sys\n"
            "from ad_arch.registry import level_of_registered, skill_class\n"
            "skill_class('ticker')\n"
            "print(sorted(m for m in sys.modules if m.startswith('skills.')))\n"
            "print(level_of_registered('watch').value, level_of_registered('user-1'))\n"
            "print(sorted(m for m in sys.modules if m.startswith('skills.')))\n")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    alone, levels, after = result.stdout.splitlines()
    assert (alone, levels) == ("['skills.ticker']", "automatic None")
    loaded = set(ast.literal_eval(after))  # watch's module and what it imports, none of the others
    assert {"skills.ticker", "skills.watch"} <= loaded and not loaded & {"skills.tally", "skills.approach",
                                                                         "skills.docking", "skills.navigate"}


def test_a_command_gets_its_own_arguments_only():
    args = build_parser("up").parse_args(["up", "-f", "a.yaml", "-f", "b.yaml"])
    assert [str(f) for f in args.file] == ["a.yaml", "b.yaml"]
    args = build_parser("sim").parse_args(["sim", "--world", "docking", "--camera-hz", "0"])
    assert (args.world, args.camera_hz) == ("docking", 0.0)
    parser = build_parser("alive", plugins=False)
    assert parser.parse_args(["alive", "sim"]).what == ["sim"]
    assert parser.parse_known_args(["up", "-f", "a.yaml"])[1] == ["-f", "a.yaml"]  # up's arguments not added


def test_an_unknown_flag_or_command_prints_a_usage_with_every_command():
    for argv, error in ((["activate", "approach", "--bogus"], "unrecognized arguments: --bogus"),
                        (["ping", "--bogus"], "unrecognized arguments: --bogus"),
                        (["upp"], "invalid choice: 'upp'")):
        result = run_ad(*argv)
        assert result.returncode == 2
        assert error in result.stderr
        listed = {line.split()[0] for line in result.stderr.splitlines() if line.startswith("  ")}
        assert listed >= CORE_NAMES | PLUGIN_NAMES, argv


def test_activate_takes_key_value_parameters_after_its_options():
    from ad_arch.cli.program import parse_command_line

    args = parse_command_line(["activate", "tally", "--wait", "target=3", "label=x"])
    assert args.params == ["target=3", "label=x"] and args.wait


def test_ad_get_shows_a_camera_frame_as_its_size_or_in_json_as_base64():
    import base64
    import json

    import numpy as np

    from ad_arch.cli import show
    from schemas import decode_as, encode
    from schemas.robot import CameraImage

    pixels = np.full((240, 320, 3), 200, dtype=np.uint8)  # 0xc8: not valid UTF-8
    frame = decode_as(encode(CameraImage.from_array(pixels, stamp=1.0)), CameraImage)
    assert json.loads(show(frame, as_json=False))["data"] == "<230400 bytes>"
    assert base64.b64decode(json.loads(show(frame, as_json=True))["data"]) == pixels.tobytes()


def test_completion_scripts_complete_every_command_and_its_options(capsys):
    from ad_arch.cli import main

    bash = run_ad("completion", "bash")
    assert bash.returncode == 0, bash.stderr
    assert subprocess.run(["bash", "-n"], input=bash.stdout, text=True).returncode == 0  # the script parses
    completed = subprocess.run(
        ["bash", "-c", 'source /dev/stdin; for line in "ad acti" "ad activate --de" "ad si"; do '
                       'read -ra COMP_WORDS <<< "$line"; COMP_CWORD=$((${#COMP_WORDS[@]} - 1)); COMP_LINE=$line; '
                       'COMP_POINT=${#line}; _shtab_ad; echo "${COMPREPLY[*]}"; done'],
        input=bash.stdout, capture_output=True, text=True)
    assert completed.stdout.splitlines() == ["activate", "--detach", "sim sim-snapshot"], completed.stderr
    assert main(["completion", "zsh"]) == 0
    zsh = capsys.readouterr().out
    assert zsh.startswith("#compdef ad") and all(f"\n    {name}:" in zsh for name in CORE_NAMES | PLUGIN_NAMES)
