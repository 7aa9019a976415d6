"""Rewrite the generated parameter table of docs/node.md.

Run in the project environment: ``python scripts/update_parameter_table.py``.
"""

from pathlib import Path

from shield_ik_ros.parameters import markdown_table

doc = Path(__file__).resolve().parents[1] / 'docs' / 'node.md'
lines = doc.read_text(encoding='utf-8').split('\n')
start = next(i for i, line in enumerate(lines) if line.startswith('| parameter | default |'))
end = start
while end < len(lines) and lines[end].startswith('|'):
    end += 1
lines[start:end] = markdown_table().split('\n')
doc.write_text('\n'.join(lines), encoding='utf-8')
