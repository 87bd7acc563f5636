"""mpmpc-params: every parameter with its value, unit, allowed range, meaning and source.

The list comes from the descriptors every node declares (mpmpc_common.parameters)
and the defaults file with its comments; with --params FILE the values are those
in force after the file's overrides (checked as a run would check them).
"""
from __future__ import annotations

import re
import sys

_LINE = re.compile(r'^(?P<indent>\s*)(?P<key>[A-Za-z_][\w]*):\s*(?P<value>[^#]*?)\s*(?:#\s*(?P<comment>.*))?$')


def yaml_comments(text: str) -> dict[str, str]:
    """Flat parameter name -> the comment on its line (or on its section's line) of a ROS 2 YAML file."""
    comments: dict[str, str] = {}
    stack: list[tuple[int, str]] = []
    for line in text.splitlines():
        match = _LINE.match(line)
        if not match:
            continue
        indent = len(match['indent'])
        while stack and stack[-1][0] >= indent:
            stack.pop()
        stack.append((indent, match['key']))
        keys = [key for _, key in stack]
        name = '.'.join(keys[keys.index('ros__parameters') + 1:]) if 'ros__parameters' in keys else ''
        if name and match['comment']:
            comments[name] = match['comment']
    return comments


def _value_text(value) -> str:
    if isinstance(value, bool):
        return str(value).lower()
    if isinstance(value, float):
        return f'{value:g}'
    if isinstance(value, list):
        return '[' + ', '.join(_value_text(v) for v in value) + ']'
    return repr(value) if value == '' else str(value)


def rows(values: dict, comments: dict[str, str]) -> list[dict[str, str]]:
    """One row per parameter: name, value, unit, allowed, meaning, source."""
    from mpmpc_common.parameters import SCHEMA
    out = []
    for name, spec in SCHEMA.items():
        section = name.rsplit('.', 1)[0]
        out.append({'name': name, 'value': _value_text(values[name]), 'unit': spec.unit or '-',
                    'allowed': spec.range_text(), 'meaning': spec.meaning,
                    'source': comments.get(name) or comments.get(section, '')})
    return out


def text_listing(table: list[dict[str, str]]) -> str:
    """Two lines a parameter: name = value [unit]; then meaning, allowed range and source, indented."""
    lines = []
    for row in table:
        unit = '' if row['unit'] == '-' else f" [{row['unit']}]"
        lines.append(f"{row['name']} = {row['value']}{unit}")
        source = f"; source: {row['source']}" if row['source'] else ''
        lines.append(f"    {row['meaning']}; allowed: {row['allowed']}{source}")
    return '\n'.join(lines)


def markdown_listing(table: list[dict[str, str]]) -> str:
    """A markdown table of the rows (docs/parameters.md)."""
    def cell(text: str) -> str:
        return text.replace('|', '\\|')
    lines = ['| parameter | default | unit | allowed | meaning | source |', '|---|---|---|---|---|---|']
    lines += ['| ' + ' | '.join(cell(row[k]) if k != 'name' else f"`{row[k]}`"
                                for k in ('name', 'value', 'unit', 'allowed', 'meaning', 'source')) + ' |'
              for row in table]
    return '\n'.join(lines)


def main(argv: list[str] | None = None) -> int:
    from mpmpc_common.cli_args import params_parser
    parser = params_parser()
    args = parser.parse_args(argv)
    from mpmpc_common.parameters import DEFAULTS_PATH, ParameterError, load_parameters
    try:
        values = load_parameters(args.params)
    except ParameterError as exc:
        print(f'mpmpc-params: {exc}', file=sys.stderr)
        return 2
    table = [row for row in rows(values, yaml_comments(DEFAULTS_PATH.read_text())) if args.pattern in row['name']]
    if not table:
        print(f'mpmpc-params: no parameter name contains {args.pattern!r}', file=sys.stderr)
        return 2
    if not args.markdown:
        print(f'# {len(table)} parameters; defaults: {DEFAULTS_PATH}'
              + (f'; overridden by {args.params}' if args.params else ''))
    print(markdown_listing(table) if args.markdown else text_listing(table))
    return 0


if __name__ == '__main__':
    sys.exit(main())
