"""The command registry: every command of the contract is registered once and names a handler that exists;
building the parser loads no heavy module and no handler; a missing parser module is an error; no library
module imports a command-line module; the dispatcher maps errors and Ctrl-C to the named exit codes."""

from __future__ import annotations

import ast
import importlib.util
import json
import pkgutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import dataset.cli as cli
from dataset.errors import EXIT_BAD_INPUT, EXIT_INTERRUPTED, EXIT_OK, EsuavError

REPO = Path(__file__).resolve().parents[1]
PACKAGES = ("dataset", "tracker", "annotator", "eval")
# the commands of docs/index.md and the README, in the order `esuav --help` lists them
COMMANDS = ["info", "convert", "dataset", "synth", "label", "detect", "train-verifier", "annotate", "review", "eval", "bench"]


def _handler_refs() -> dict[str, object]:
    refs = {name: p.get_default("handler") for name, p in cli.command_parsers().items()}
    for action in ("build", "check"):
        refs[f"dataset {action}"] = cli.build_parser().parse_args(["dataset", action, "DIR"]).handler
    return refs


def test_every_command_is_registered_once_with_a_handler_that_exists():
    refs = _handler_refs()
    assert [n for n in refs if " " not in n] == COMMANDS
    for name, ref in refs.items():
        if name == "dataset":  # the group itself prints its help
            assert callable(ref)
            continue
        assert isinstance(ref, str), f"{name}: the handler is named, not imported at parser-build time"
        fn = cli.resolve_handler(ref)
        assert callable(fn) and fn.__module__ == ref.partition(":")[0], name


def _in_fresh_python(code: str) -> dict:
    r = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, check=True)
    return json.loads(r.stdout.strip().splitlines()[-1])


def test_building_the_parser_loads_no_heavy_module_and_no_handler():
    out = _in_fresh_python(
        "import json, sys\n"
        "import dataset.cli as cli\n"
        "cli.build_parser().parse_args(['info', 'x.h5'])\n"
        "print(json.dumps(sorted(sys.modules)))\n")
    heavy = {"numpy", "numba", "h5py", "torch", "viser", "scipy", "cv2", "pandas", "matplotlib"}
    assert heavy.isdisjoint(out)
    handlers = {ref.partition(":")[0] for ref in _handler_refs().values() if isinstance(ref, str)}
    assert handlers.isdisjoint(out)
    assert set(cli.PARSER_MODULES) <= set(out)


def test_a_missing_parser_module_is_an_error(monkeypatch):
    monkeypatch.setattr(cli, "PARSER_MODULES", (*cli.PARSER_MODULES, "tracker.no_such_cli_parser"))
    with pytest.raises(ModuleNotFoundError, match="no_such_cli_parser"):
        cli.build_parser()
    with pytest.raises(ValueError, match="module:function"):
        cli.resolve_handler("dataset.commands.cmd_info")


def _is_cli(name: str) -> bool:
    last = name.rsplit(".", 1)[-1]
    return "cli" in last or last == "commands"


def _library_modules() -> list[str]:
    names = []
    for pkg in PACKAGES:
        names.append(pkg)
        for m in pkgutil.walk_packages([str(REPO / pkg)], prefix=f"{pkg}."):
            names.append(m.name)
    return [n for n in names if not _is_cli(n)]


def test_no_library_module_imports_a_command_line_module():
    libs = _library_modules()
    assert {"dataset.scan", "tracker.detector.api", "tracker.label", "eval.bench.run_detector"} <= set(libs)
    out = _in_fresh_python(
        "import importlib, json, sys\n"
        f"for name in {libs!r}:\n"
        "    importlib.import_module(name)\n"
        "print(json.dumps(sorted(sys.modules)))\n")
    ours = [m for m in out if m.split(".")[0] in PACKAGES]
    assert set(libs) <= set(ours)  # every library module did import
    assert [m for m in ours if _is_cli(m)] == []
    # nor later, when a function runs: no import statement anywhere in a library module names a CLI module
    found = []
    for name in libs:
        spec = importlib.util.find_spec(name)
        tree = ast.parse(Path(spec.origin).read_text())
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module:
                targets = [node.module] + [f"{node.module}.{a.name}" for a in node.names]
            else:
                continue
            found += [f"{name}:{node.lineno} {t}" for t in targets
                      if t.split(".")[0] in PACKAGES and _is_cli(t)]
    assert found == []


def test_dispatch_exit_codes(monkeypatch, capsys, tmp_path):
    import dataset.commands

    def interrupted(args):
        raise KeyboardInterrupt

    def bad(args):
        raise EsuavError("not an event file", path=args.file)

    monkeypatch.setattr(dataset.commands, "cmd_info", interrupted)
    assert cli.main(["info", "x.h5"]) == EXIT_INTERRUPTED == 130
    assert capsys.readouterr().err == "esuav info: interrupted\n"
    monkeypatch.setattr(dataset.commands, "cmd_info", bad)
    assert cli.main(["info", "x.h5"]) == EXIT_BAD_INPUT == 2
    assert capsys.readouterr().err == "esuav info: error: x.h5: not an event file\n"
    assert cli.main([]) == EXIT_BAD_INPUT and "COMMAND" in capsys.readouterr().out
    monkeypatch.setattr(dataset.commands, "cmd_info", lambda args: None)
    assert cli.main(["info", "x.h5"]) == EXIT_OK == 0


def test_scan_counts_what_the_arrays_hold(tmp_path):
    from dataset.eventfile import write_event_file
    from dataset.events import Events
    from dataset.readers import open_recording
    from dataset.scan import scan

    rng = np.random.default_rng(3)
    n = 5000
    t = np.sort(rng.integers(1_000, 9_000_000, n)).astype(np.int64)
    p = rng.integers(0, 2, n).astype(np.uint8)
    ev = Events(rng.integers(0, 64, n).astype(np.uint16), rng.integers(0, 48, n).astype(np.uint16), t, p)
    path = tmp_path / "ev.h5"
    write_event_file(path, ev, width=64, height=48)
    rec = open_recording(path)
    d = np.diff(t)
    i = int(np.argmax(d))
    assert scan(rec, 777) == {"n_events": n, "t_start_us": int(t[0]), "t_end_us": int(t[-1]),
                              "n_on": int(p.sum()), "largest_gap": (int(d[i]), i + 1, int(t[i]))}
