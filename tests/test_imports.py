"""The package's imports: no module imports another that imports it back, public names are
exported where users look for them, and the command line stays light until a command runs."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "embodied_algos"


def _modules() -> dict[str, Path]:
    out = {}
    for path in sorted(PACKAGE.rglob("*.py")):
        parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
        out[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    return out


def _lazy_exports(tree: ast.Module, package: str) -> dict[str, str]:
    """A package's ``_EXPORTS = {name: module}`` (what its ``__getattr__`` imports on use)."""
    for node in tree.body:
        if isinstance(node, ast.Assign) and any(isinstance(t, ast.Name) and t.id == "_EXPORTS" for t in node.targets):
            table = ast.literal_eval(node.value)
            return {k: v if v.startswith("embodied_algos") else f"{package}.{v}" for k, v in table.items()}
    return {}


def import_graph() -> dict[str, set[str]]:
    """module -> the package modules it imports, from every import statement (top level, inside
    functions, and the names a package's ``__getattr__`` loads lazily)."""
    mods = _modules()
    trees = {m: ast.parse(p.read_text()) for m, p in mods.items()}
    exports = {m: _lazy_exports(trees[m], m) for m, p in mods.items() if p.name == "__init__.py"}
    graph: dict[str, set[str]] = {m: set() for m in mods}
    for m, tree in trees.items():
        package = m if mods[m].name == "__init__.py" else m.rsplit(".", 1)[0]
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                graph[m] |= {a.name for a in node.names if a.name in mods}
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    keep = package.split(".")[: len(package.split(".")) - node.level + 1]
                    base = ".".join([*keep, base] if base else keep)
                for alias in node.names:
                    full = f"{base}.{alias.name}"
                    if full in mods:
                        graph[m].add(full)
                    elif alias.name in exports.get(base, {}):
                        graph[m].add(exports[base][alias.name])
                    elif base in mods:
                        graph[m].add(base)
        # (a package's own _EXPORTS are no edges: they load on attribute access, after the package
        # is initialised; a name imported from a package is an edge to the module defining it)
        graph[m].discard(m)
    return graph


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One import cycle ``[a, b, ..., a]``, or None (depth-first search, three colours)."""
    state: dict[str, int] = {}  # 1: on the current path, 2: done
    path: list[str] = []

    def visit(node: str) -> list[str] | None:
        state[node] = 1
        path.append(node)
        for nxt in sorted(graph[node]):
            if state.get(nxt) == 1:
                return path[path.index(nxt):] + [nxt]
            if nxt not in state and (found := visit(nxt)) is not None:
                return found
        path.pop()
        state[node] = 2
        return None

    for node in sorted(graph):
        if node not in state and (found := visit(node)) is not None:
            return found
    return None


def test_the_cycle_finder_finds_cycles():
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b", "c"}, "b": {"c"}, "c": set()}) is None


def test_no_module_imports_one_that_imports_it_back():
    graph = import_graph()
    assert "embodied_algos.api" in graph["embodied_algos.cli"]  # the graph sees the edges,
    assert "embodied_algos.residual_sac.pretrain" in graph["embodied_algos.cli"]  # lazy ones too
    cycle = find_cycle(graph)
    assert cycle is None, "import cycle: " + " -> ".join(cycle)


def test_the_command_line_and_the_sweep_sit_on_the_api_not_on_each_other():
    graph = import_graph()
    sweep = {m for m in graph if m.startswith("embodied_algos.sweep")}
    assert not any("embodied_algos.cli" in graph[m] for m in sweep)
    assert "embodied_algos.api" in graph["embodied_algos.sweep.cell"]


@pytest.mark.slow
def test_every_module_imports_first_in_a_fresh_interpreter():
    """Each module imported with none of the package loaded before it (third-party modules stay
    cached between them, so one interpreter does it in the time of one torch import)."""
    code = (
        "import importlib, sys\n"
        "failed = []\n"
        f"for name in {sorted(_modules())!r}:\n"
        "    for loaded in [m for m in sys.modules if m == 'embodied_algos' or m.startswith('embodied_algos.')]:\n"
        "        del sys.modules[loaded]\n"
        "    try:\n"
        "        importlib.import_module(name)\n"
        "    except Exception as err:\n"
        "        failed.append(f'{name}: {type(err).__name__}: {err}')\n"
        "print('\\n'.join(failed) or 'ok')\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert proc.stdout.strip().splitlines()[-1] == "ok", proc.stdout


def test_public_classes_are_exported_from_their_packages():
    import embodied_algos
    import embodied_algos.edpf_bdr as edpf
    import embodied_algos.residual_sac as rsac
    from embodied_algos.edpf_bdr.trainer import EDPFTrainer
    from embodied_algos.residual_sac.replay import FrameStackReplayBuffer
    from embodied_algos.residual_sac.residual_sac import ResidualSAC

    assert rsac.ResidualSAC is ResidualSAC and rsac.FrameStackReplayBuffer is FrameStackReplayBuffer
    assert edpf.EDPFTrainer is EDPFTrainer and embodied_algos.ResidualSAC is ResidualSAC
    for package in (embodied_algos, edpf, rsac):
        missing = [name for name in package.__all__ if not hasattr(package, name)]
        assert not missing, (package.__name__, missing)
        assert set(package.__all__) <= set(dir(package))
    with pytest.raises(AttributeError, match="has no attribute 'NoSuchThing'"):
        rsac.NoSuchThing  # noqa: B018


def _imported_after(code: str) -> set[str]:
    """The top-level modules loaded after ``code`` runs in a fresh interpreter (its output hidden)."""
    body = "".join(f"    {line}\n" for line in code.splitlines())
    probe = ("import contextlib, io, sys\nwith contextlib.redirect_stdout(io.StringIO()):\n" + body
             + "print(' '.join(sorted(m.split('.')[0] for m in sys.modules)))")
    proc = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr[-2000:]
    return set(proc.stdout.split())


HEAVY = {"torch", "tensordict", "torchrl", "benchmarl", "stable_baselines3", "rl_zoo3", "ray", "robosuite"}


def test_embodied_help_imports_nothing_heavy():
    loaded = _imported_after(
        "from embodied_algos.cli import main\n"
        "for argv in (['--help'], ['train', '--help'], ['eval', '--help']):\n"
        "    try:\n"
        "        main(argv)\n"
        "    except SystemExit as exc:\n"
        "        assert exc.code == 0, exc.code\n"
    )
    assert not loaded & HEAVY, sorted(loaded & HEAVY)


def test_importing_the_packages_and_the_api_imports_nothing_heavy():
    loaded = _imported_after("import embodied_algos, embodied_algos.api, embodied_algos.edpf_bdr, "
                             "embodied_algos.residual_sac, embodied_algos.sweep")
    assert not loaded & HEAVY, sorted(loaded & HEAVY)
