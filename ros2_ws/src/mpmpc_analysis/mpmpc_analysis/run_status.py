"""How a run ended, in one word and an exit code: ``ok`` only when nothing went wrong (no rclpy).

Status words (``--json`` ``status``; ``status_reasons`` holds one line per reason):

- ``ok`` (exit 0): the run completed, every controller's legs stayed within the ``operability.*`` limits,
  no foreign node or publisher was on the graph, the nodes dropped no more chain messages than noise,
  no deadline was missed.
- ``degraded:<reason>[,<reason>...]`` (exit 3): it completed and is scored, but ``operability``,
  ``foreign_graph``, ``foreign_publishers``, ``dropped_messages``, ``deadline_misses`` or ``imu_fault`` (a
  driver's IMU, ``safety.imu_source: driver``, showed a second source: the predictor and controller latched
  the fault and stopped using its values) happened.
- ``failed:<reason>`` (exit 1): ``node_failed`` (a node died: its signal or exit code, or its exception as
  one named line), ``graph_failed`` (did not come up, stalled) or ``foreign_graph`` (another graph on the
  run's ROS domain at start, refused).
- ``interrupted`` (exit 130): Ctrl-C or SIGTERM.

Exit 2 stays what every program gives for input it refuses before a run (a bad parameter, an unwritable
output path).
"""
from __future__ import annotations

from typing import Iterable, Mapping, Sequence

EXIT_OK, EXIT_FAILED, EXIT_REFUSED, EXIT_DEGRADED, EXIT_INTERRUPTED = 0, 1, 2, 3, 130
DEGRADED_REASONS = ('operability', 'foreign_graph', 'foreign_publishers', 'dropped_messages', 'deadline_misses',
                    'imu_fault')
FAILED_REASONS = ('node_failed', 'graph_failed', 'foreign_graph')

# metric of controllers.<mode>, its parameter, label with unit (mpmpc_analysis.workability's LIMITS)
OPERABILITY = (('error_max_mm', None, 'operability.leg_error_max_mm', 'max leg error', 'mm'),
               ('residual_max', 'roll_deg', 'operability.residual_roll_deg', 'max residual roll', 'deg'),
               ('residual_max', 'pitch_deg', 'operability.residual_pitch_deg', 'max residual pitch', 'deg'),
               ('residual_max', 'heave_mm', 'operability.residual_heave_mm', 'max residual heave', 'mm'))
# Chain messages a node may drop in a run without a fault: a real-time start-up (the first samples
# before every clock agrees) dropped at most a few here; anything a foreign publisher or a broken node
# causes is a stream of them. Per node: more than this many, and more than this share of the samples.
DROP_NOISE_COUNT = 5
DROP_NOISE_SHARE = 1e-3


def operability_reasons(doc: Mapping, params: Mapping) -> list[str]:
    """One line per controller whose run left an operability limit (a NaN score leaves it too)."""
    lines = []
    for mode, scores in doc['controllers'].items():
        out = []
        for key, sub, limit, label, unit in OPERABILITY:
            value = scores[key] if sub is None else scores[key][sub]
            if not value <= params[limit]:
                out.append(f'{label} {value:.3f} {unit} > {params[limit]:g} {unit} ({limit})')
        if out:
            lines.append(f'{mode}: outside the operability limits: ' + '; '.join(out))
    return lines


def dropped(counters: Mapping[str, int]) -> int:
    """A node's dropped chain messages: every ``dropped_*`` counter and ``bad_messages``."""
    return sum(v for k, v in counters.items() if k.startswith('dropped_')) + counters.get('bad_messages', 0)


def drop_reasons(nodes: Mapping[str, Mapping[str, Mapping[str, int]]], samples: int) -> list[str]:
    """One line per run and node that dropped more chain messages than noise; ``nodes``: mode -> node ->
    counters (the launcher's ``graph.nodes``), ``samples`` per run."""
    noise = max(DROP_NOISE_COUNT, DROP_NOISE_SHARE * samples)
    lines = []
    for mode, by_node in nodes.items():
        for node, counters in by_node.items():
            n = dropped(counters)
            if n > noise:
                worst = sorted(((v, k) for k, v in counters.items()
                                if (k.startswith('dropped_') or k == 'bad_messages') and v), reverse=True)[:3]
                lines.append(f'{mode}: {node} dropped {n} chain messages (noise: {noise:g}): '
                             + ', '.join(f'{k} {v}' for v, k in worst))
    return lines


def imu_fault_reasons(nodes: Mapping[str, Mapping[str, Mapping[str, object]]]) -> list[str]:
    """One line per run and node whose driver-IMU guard latched a fault (``imu_source_fault`` 1)."""
    return [f'{mode}: {node} latched an IMU source fault at {int(counters.get("imu_fault_at_ns", -1)) / 1e9:.3f} s '
            '(a second source on /imu): its values unused from then on'
            for mode, by_node in nodes.items() for node, counters in by_node.items()
            if int(counters.get('imu_source_fault', 0))]


def deadline_reasons(graph: Mapping) -> list[str]:
    """Real time: the scored samples whose command missed its plant tick."""
    misses = graph.get('deadline_misses') or 0
    return [f'{misses} deadline misses in the scored samples'] if misses else []


def status_word(failure: str | None, reasons: Mapping[str, Sequence[str]] | Iterable[str]) -> str:
    """``failed:<failure>`` (or ``interrupted``) if given, else ``degraded:<reasons with lines>``, else ``ok``."""
    if failure == 'interrupted':
        return 'interrupted'
    if failure is not None:
        return f'failed:{failure}'
    kinds = [k for k in DEGRADED_REASONS if k in reasons and (not isinstance(reasons, Mapping) or reasons[k])]
    return 'degraded:' + ','.join(kinds) if kinds else 'ok'


def exit_code(status: str) -> int:
    """The exit code of a status word."""
    if status == 'ok':
        return EXIT_OK
    if status == 'interrupted':
        return EXIT_INTERRUPTED
    return EXIT_DEGRADED if status.startswith('degraded:') else EXIT_FAILED


def status_lines(status: str, lines: Iterable[str]) -> list[str]:
    """What a program prints beside its results: ``status <word>`` and one indented line per reason."""
    return [f'status {status}'] + [f'  {line}' for line in lines]
