"""Every relative link in the README, the changelog and docs/ resolves inside the repository.

A link names a file the repository tracks (or, outside a git checkout, an existing file), never
a path outside the repository; a ``#fragment`` names a heading of the target page (GitHub's
anchors). Links in code are not links.
"""

from pathlib import Path
import re
import subprocess

import pytest

ROOT = Path(__file__).resolve().parents[1]
PAGES = sorted([ROOT / 'README.md', ROOT / 'CHANGELOG.md', *(ROOT / 'docs').glob('*.md')])
LINK = re.compile(r'!?\[[^\]]*\]\(\s*<?([^)\s>]+)>?(?:\s+"[^"]*")?\s*\)')
FENCE = re.compile(r'^(```|~~~).*?^\1', re.M | re.S)
CODE = re.compile(r'(`+).+?\1', re.S)


def _tracked():
    try:
        out = subprocess.run(['git', 'ls-files', '-z'], cwd=ROOT, capture_output=True,
                             check=True, timeout=60).stdout
    except (OSError, subprocess.SubprocessError):
        return None
    files = {ROOT / p for p in out.decode().split('\0') if p}
    return files | {d for f in files for d in f.parents}


TRACKED = _tracked()


def _prose(text):
    return CODE.sub('', FENCE.sub('', text))


def _anchors(page):
    """GitHub's heading anchors of a page: lower case, punctuation dropped, spaces as '-'."""
    seen, anchors = {}, set()
    for line in FENCE.sub('', page.read_text(encoding='utf-8')).splitlines():
        heading = re.match(r'#{1,6}\s+(.*?)\s*#*\s*$', line)
        if not heading:
            continue
        slug = re.sub(r'[^\w\- ]', '', heading.group(1).lower()).replace(' ', '-')
        count = seen.get(slug, 0)
        seen[slug] = count + 1
        anchors.add(slug if count == 0 else f'{slug}-{count}')
    return anchors


def _links(page):
    for target in LINK.findall(_prose(page.read_text(encoding='utf-8'))):
        if not re.match(r'[a-z][a-z0-9+.-]*:', target):    # http:, https:, mailto: ...
            yield target


def test_the_pages_exist():
    names = {p.relative_to(ROOT).as_posix() for p in PAGES}
    for page in ('README.md', 'CHANGELOG.md', 'docs/node.md', 'docs/architecture.md',
                 'docs/benchmarks.md'):
        assert page in names, page


@pytest.mark.parametrize('page', PAGES, ids=lambda p: p.relative_to(ROOT).as_posix())
def test_relative_links_resolve(page):
    bad = []
    for target in _links(page):
        path, _, fragment = target.partition('#')
        file = (page.parent / path).resolve() if path else page
        if ROOT not in (file, *file.parents):
            bad.append(f'{target}: outside the repository')
        elif not file.exists() or (TRACKED is not None and file not in TRACKED):
            bad.append(f'{target}: no such file in the repository')
        elif fragment and file.suffix == '.md' and fragment not in _anchors(file):
            bad.append(f'{target}: no heading #{fragment} in {file.relative_to(ROOT)}')
    assert not bad, '\n'.join(bad)


@pytest.mark.parametrize('page', PAGES, ids=lambda p: p.relative_to(ROOT).as_posix())
def test_nothing_cites_a_path_outside_the_repository(page):
    text = page.read_text(encoding='utf-8')
    # The design folder beside the checkout is not part of the project (spelled in two parts
    # so that this file does not cite it either).
    assert '..' + '/shared' not in text
    assert not re.search(r'(?<![\w.])/(work|home|root|tmp)/', text)
