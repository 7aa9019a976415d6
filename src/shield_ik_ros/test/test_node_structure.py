"""node.py stays wiring (docs/architecture.md): the node class under 350 lines, each method
under 50. Decisions belong in the ROS-free modules, topics in node_io.py; the node grew past
the limit once, with the ring cycle, unnoticed."""

import ast
from pathlib import Path

NODE = Path(__file__).resolve().parents[1] / 'shield_ik_ros' / 'node.py'


def lengths(tree, name):
    cls = next(n for n in tree.body if isinstance(n, ast.ClassDef) and n.name == name)
    methods = {m.name: m.end_lineno - m.lineno + 1 for m in cls.body
               if isinstance(m, (ast.FunctionDef, ast.AsyncFunctionDef))}
    return cls.end_lineno - cls.lineno + 1, methods


def test_the_node_class_is_short_and_its_methods_are_shorter():
    total, methods = lengths(ast.parse(NODE.read_text(encoding='utf-8')), 'ShieldIkNode')
    assert {'tick', '_configure', 'on_set_parameters'} <= set(methods)   # the class was read
    assert total < 350, f'ShieldIkNode is {total} lines'
    long = {name: n for name, n in methods.items() if n >= 50}
    assert not long, long
