"""The README and docs/: every relative link and image resolves, the README fits a screen
or four, and the shipped configs load and are the ones the README uses."""
from __future__ import annotations

import re
from pathlib import Path

import pytest

from rpe_core.config import load_config

ROOT = Path(__file__).resolve().parents[2]
README = ROOT / 'README.md'
MAX_README_LINES = 220
FENCE = re.compile(r'^```.*?^```', re.M | re.S)
INLINE_CODE = re.compile(r'`[^`\n]*`')
# [text](target) and ![alt](target); the target ends at whitespace or ')'
LINK = re.compile(r'!?\[[^\]]*\]\(\s*([^)\s]+)(?:\s+"[^"]*")?\s*\)')
EXTERNAL = ('http://', 'https://', 'mailto:')


def markdown_files() -> list[Path]:
    return [README] + sorted((ROOT / 'docs').rglob('*.md'))


def relative_targets(path: Path) -> list[str]:
    """The relative link and image targets of a markdown file, outside code."""
    text = INLINE_CODE.sub('', FENCE.sub('', path.read_text(encoding='utf-8')))
    return [t for t in LINK.findall(text) if not t.startswith(EXTERNAL + ('#',))]


def test_the_link_pattern_finds_links_and_images_but_not_code(tmp_path):
    page = tmp_path / 'page.md'
    page.write_text('[a](x.md) ![img](pics/p.png) [web](https://example.org) [top](#top)\n'
                    '`[not](code.md)`\n```\n[nor](fenced.md)\n```\n[b](y.md#part "title")\n')
    assert relative_targets(page) == ['x.md', 'pics/p.png', 'y.md#part']


@pytest.mark.parametrize('path', markdown_files(), ids=lambda p: str(p.relative_to(ROOT)))
def test_every_relative_link_and_image_resolves(path):
    missing = []
    for target in relative_targets(path):
        file_part = target.split('#', 1)[0]
        if file_part and not (path.parent / file_part).exists():
            missing.append(target)
    assert not missing, f'{path.relative_to(ROOT)}: links that resolve to nothing: {missing}'


def test_readme_is_short_and_links_the_docs():
    lines = README.read_text(encoding='utf-8').splitlines()
    assert len(lines) <= MAX_README_LINES, f'README.md has {len(lines)} lines'
    linked = set(relative_targets(README))
    for page in sorted((ROOT / 'docs').glob('*.md')):
        assert f'docs/{page.name}' in linked, f'README.md does not link docs/{page.name}'
    assert any(t.endswith('.png') for t in linked), 'README.md shows no curve image'


def test_shipped_configs_load_and_the_readme_uses_them():
    readme = README.read_text(encoding='utf-8')
    configs = {p.stem: p for p in sorted((ROOT / 'configs').glob('*.yaml'))}
    assert set(configs) == {'paper', 'reference', 'quick'}
    loaded = {name: load_config(path) for name, path in configs.items()}
    for name in configs:
        assert f'configs/{name}.yaml' in readme
    paper, reference, quick = loaded['paper'], loaded['reference'], loaded['quick']
    assert (paper.algo, paper.buffer, paper.env, paper.preset) == \
        ('td3', 'rpe', 'HalfCheetah-v4', 'paper')
    assert paper.steps == 1_000_000 and paper.eval_every == 10_000
    assert paper.to_dict() == load_config(None, {'env': 'HalfCheetah-v4'}).to_dict(), \
        'paper.yaml should restate the defaults, not change them'
    assert reference.preset == 'reference'
    assert reference.replay['priority_form'] == 'reference'      # the preset applied
    # the smoke run trains: more steps than its random warm-up, enough for a batch
    assert quick.steps > quick.start_steps >= quick.agent.batch_size
    assert quick.steps * quick.agent.hidden[0] < paper.steps * paper.agent.hidden[0] / 1000
