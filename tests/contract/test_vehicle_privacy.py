"""The vehicle's line: no module outside ``autopilot/vehicle.py`` reads or writes a ``_``-prefixed
attribute of the ``Vehicle`` (what the node, the protocol machines and the tests need is a public
method or property), and the autopilot's own modules never assign the vehicle's fields (they
call its methods: ``set_failsafe_flags``, ``arm``, ...).

An AST scan, as tests/contract/test_package_boundaries.py: the ``Vehicle``'s attribute names are
read from its class (``self.x`` assignments, methods); a use from outside is ``<expr>._x`` with
``_x`` one of its private names and ``<expr>`` a vehicle as the code base names one (its last
name ``vehicle``, ``v``, ``core``, ...: ``self.vehicle``, ``rig.v``; another class's ``_x`` of
the same name, on a controller ``ca``, is not the vehicle's). A field write is
``<vehicle>.field = ...`` in the autopilot's own modules."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
VEHICLE = ROOT / "autopilot" / "vehicle.py"
SCANNED = ("autopilot", "sitl_plant", "gcs_tools", "benchmarks", "examples", "tests")
VEHICLE_NAMES = {"vehicle", "v", "core", "veh"}  # the last name of an expression that is one


def _is_vehicle(expr: ast.expr) -> bool:
    last = expr.id if isinstance(expr, ast.Name) else (
        expr.attr if isinstance(expr, ast.Attribute) else None)
    return last in VEHICLE_NAMES


def vehicle_attributes(path: Path = VEHICLE) -> set[str]:
    """Every attribute the ``Vehicle`` class defines: methods, properties, ``self.x`` fields."""
    tree = ast.parse(path.read_text(), str(path))
    cls = next(n for n in tree.body if isinstance(n, ast.ClassDef) and n.name == "Vehicle")
    names = {n.name for n in cls.body if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef))}
    for node in ast.walk(cls):
        targets = (node.targets if isinstance(node, ast.Assign) else
                   [node.target] if isinstance(node, (ast.AnnAssign, ast.AugAssign)) else [])
        for t in targets:
            for el in (t.elts if isinstance(t, ast.Tuple) else [t]):
                if isinstance(el, ast.Attribute) and isinstance(el.value, ast.Name) \
                        and el.value.id == "self":
                    names.add(el.attr)
    return names


def private_uses(path: Path, private: set[str], root: Path = ROOT) -> list[str]:
    """``<vehicle>._x`` (read or write) with ``_x`` a private name of the Vehicle."""
    found = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Attribute) and node.attr in private and _is_vehicle(node.value):
            found.append(f"{path.relative_to(root)}:{node.lineno}: {ast.unparse(node)}")
    return found


def field_writes(path: Path, fields: set[str], root: Path = ROOT) -> list[str]:
    """Assignments to ``<vehicle>.field``."""
    found = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        targets = (node.targets if isinstance(node, ast.Assign) else
                   [node.target] if isinstance(node, (ast.AnnAssign, ast.AugAssign)) else [])
        for t in targets:
            for el in (t.elts if isinstance(t, ast.Tuple) else [t]):
                if isinstance(el, ast.Attribute) and el.attr in fields \
                        and _is_vehicle(el.value):
                    found.append(f"{path.relative_to(root)}:{node.lineno}: {ast.unparse(el)}")
    return found


def _files(packages) -> list[Path]:
    return [p for pkg in packages for p in sorted((ROOT / pkg).rglob("*.py"))
            if p != VEHICLE and ".venv" not in p.parts]


def test_the_vehicle_has_private_names_to_protect():
    private = {n for n in vehicle_attributes() if n.startswith("_") and not n.startswith("__")}
    assert {"_mode_obj", "_runup_end_s", "_emit", "_enter"} <= private


def test_no_module_outside_vehicle_py_touches_a_private_attribute_of_the_vehicle():
    private = {n for n in vehicle_attributes() if n.startswith("_") and not n.startswith("__")}
    files = _files(SCANNED)
    assert len(files) > 100  # the packages were found
    uses = [u for p in files for u in private_uses(p, private)]
    assert not uses, "private Vehicle attributes used outside vehicle.py:\n" + "\n".join(uses)


def test_the_autopilot_never_assigns_a_field_of_the_vehicle():
    fields = {n for n in vehicle_attributes() if not n.startswith("__")}
    uses = [u for p in _files(("autopilot",)) for u in field_writes(p, fields)]
    assert not uses, "Vehicle fields assigned outside vehicle.py:\n" + "\n".join(uses)


def test_the_checker_sees_a_private_use_and_a_field_write(tmp_path):
    bad = tmp_path / "bad.py"
    bad.write_text("x = rig.v._mode_obj\n"
                   "self.vehicle._runup_end_s = None\n"
                   "self._mode_obj = 1\n"  # another class's own attribute: not the vehicle's
                   "assert ca._runup_end_s\n"  # nor a controller's of the same name
                   "x = sim.vehicle._runup_end_s\n"
                   "v.failsafe_flags = 3\n"
                   "self.vehicle.armed, y = True, 1\n"
                   "v.arm()\n")
    private = {"_mode_obj", "_runup_end_s"}
    assert [u.split(": ")[1] for u in private_uses(bad, private, tmp_path)] == [
        "rig.v._mode_obj", "self.vehicle._runup_end_s", "sim.vehicle._runup_end_s"]
    assert sorted(u.split(": ")[1] for u in field_writes(bad, {"failsafe_flags", "armed"},
                                                          tmp_path)) == [
        "self.vehicle.armed", "v.failsafe_flags"]
