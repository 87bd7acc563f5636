"""mpmpc-params: every key of the defaults file, with its value, unit, range, meaning and source."""
import re
from pathlib import Path

import yaml

from mpmpc_bringup import params_cli
from mpmpc_common.parameters import DEFAULTS_PATH, SCHEMA, flatten


def _listed(text: str) -> dict[str, str]:
    return dict(re.findall(r'^(\S+) = (.*?)(?: \[[^\]]+\])?$', text, flags=re.M))


def test_lists_every_key_of_the_defaults_file_with_its_value(capsys):
    assert params_cli.main([]) == 0
    listed = _listed(capsys.readouterr().out)
    defaults = flatten(yaml.safe_load(DEFAULTS_PATH.read_text())['/**']['ros__parameters'])
    assert set(listed) == set(defaults)
    for name, value in defaults.items():
        assert listed[name] == params_cli._value_text(value), name


def test_each_entry_has_unit_range_meaning_and_source(capsys):
    assert params_cli.main(['sea.hs_m']) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[1] == 'sea.hs_m = 2.1 [m]'
    assert out[2] == ('    significant wave height; allowed: a number in (0, 20]; '
                      'source: paper II.A: class-four sea, significant wave height')


def test_markdown_table_has_a_row_per_parameter(capsys):
    assert params_cli.main(['--markdown']) == 0
    rows = [line for line in capsys.readouterr().out.splitlines() if line.startswith('| `')]
    assert len(rows) == len(SCHEMA)
    assert rows[0].startswith('| `timing.sample_time_s` | 0.01 | s | a number in (0, 0.1] |')


def test_shows_an_override_file_in_force_and_refuses_a_bad_one(tmp_path, capsys):
    good = tmp_path / 'sea.yaml'
    good.write_text('/**:\n  ros__parameters:\n    sea: {hs_m: 3.0}\n')
    assert params_cli.main(['sea.hs_m', '--params', str(good)]) == 0
    assert 'sea.hs_m = 3 [m]' in capsys.readouterr().out
    bad = tmp_path / 'bad.yaml'
    bad.write_text('/**:\n  ros__parameters:\n    sea: {hs_mm: 3.0}\n')
    assert params_cli.main(['--params', str(bad)]) == 2
    assert "did you mean 'sea.hs_m'?" in capsys.readouterr().err
    assert params_cli.main(['no_such_thing']) == 2


def test_docs_table_is_current(capsys):
    assert params_cli.main(['--markdown']) == 0
    table = capsys.readouterr().out
    docs = (Path(__file__).parents[1] / 'docs' / 'parameters.md').read_text()
    assert table in docs
