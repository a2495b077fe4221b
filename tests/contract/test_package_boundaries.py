"""The package line: code outside ``autopilot`` (the simulator, the ground tools, benchmarks,
examples) uses only its public names, so that the autopilot's own modules can change without
breaking them."""

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
OUTSIDE = ("sitl_plant", "gcs_tools", "benchmarks", "examples")


def _private_uses(path: Path, root: Path = ROOT) -> list[str]:
    """Every ``autopilot`` module or name that ``path`` imports with a ``_``-prefixed part."""
    found = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names if a.name.split(".")[0] == "autopilot"]
            found += [n for n in names if any(p.startswith("_") for p in n.split("."))]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module \
                and node.module.split(".")[0] == "autopilot":
            parts = node.module.split(".")
            for alias in node.names:
                if any(p.startswith("_") for p in parts + [alias.name]):
                    found.append(f"{node.module}.{alias.name}")
    return [f"{path.relative_to(root)}: {name}" for name in found]


def test_no_module_outside_autopilot_imports_a_private_name_of_autopilot():
    files = [p for pkg in OUTSIDE for p in sorted((ROOT / pkg).rglob("*.py"))]
    assert len(files) > 30  # the packages were found
    uses = [u for p in files for u in _private_uses(p)]
    assert not uses, "private autopilot names used outside autopilot:\n" + "\n".join(uses)


def test_the_checker_sees_a_private_import(tmp_path):
    bad = tmp_path / "bad.py"
    bad.write_text("from autopilot.control import _compiled as cp\n"
                   "from autopilot.control._jit_cache import jit\n"
                   "import autopilot.control._compiled\n"
                   "from autopilot.control.kernels import jit\n")
    uses = [u.split(": ")[1] for u in _private_uses(bad, tmp_path)]
    assert sorted(uses) == ["autopilot.control._compiled", "autopilot.control._compiled",
                    "autopilot.control._jit_cache.jit"]

