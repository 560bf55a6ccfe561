"""docs/CONTRACT.md against the code: parameters, topics, JSON fields and trial events.

Plain pytest, no ROS: the nodes' parameters, topics and JSON dictionaries are read off
their source with ``ast`` (the tables of every ``declare_parameters(...)``,
``create_publisher(...)``, ``create_subscription(...)``, the dictionary literals they
publish), the trial events from a run of the in-process loop (``sim_loop.SimLoop``), the
analysis results from the analysis of a bag that loop recorded.
Each check goes both ways where the document lists a closed set: a parameter, topic or
field the code has and the document lacks fails, and so does one the document keeps
after the code dropped it.
"""

import ast
import importlib
import math
from pathlib import Path
import re

from haptic_settle.analysis import analyze_bag
from haptic_settle.experiment.adaptive import AdaptiveSchedule, SearchSettings
from haptic_settle.experiment.parameters import PARAMETERS
from haptic_settle.experiment.runner import Runner, TrialSettings
from haptic_settle.experiment.schedules import GridSchedule
from haptic_settle.nodes import runtime
from haptic_settle.records.verdict import Verdict
import pytest
from sim_loop import PERIOD, record, SimLoop

ROOT = Path(__file__).resolve().parents[1]
CONTRACT_PATH = ROOT / 'docs' / 'CONTRACT.md'
NODES = ROOT / 'haptic_settle' / 'nodes'
NODE_FILES = ('joint_driver', 'virtual_wall', 'delay_injection', 'controller', 'experiment',
              'analysis')
#: Names an expression in a parameter declaration may use (defaults and ranges).
_EVAL_NAMES = {'float': float, 'range': range, 'math': math, 'inf': math.inf}
_ARRAY_TYPES = {str: 'string[]', float: 'double[]', int: 'integer[]'}
_SCALAR_TYPES = {float: 'double', int: 'integer', bool: 'bool', str: 'string'}


# -- the document ------------------------------------------------------------------------

def _sections(text: str, level: int) -> dict[str, str]:
    """Map each heading of ``level`` (``##``: 2) to the text under it."""
    marker = '#' * level + ' '
    sections, name, lines = {}, None, []
    for line in text.splitlines():
        if line.startswith(marker):
            if name is not None:
                sections[name] = '\n'.join(lines)
            name, lines = line[len(marker):].strip(), []
        elif name is not None:
            if re.match(rf'#{{1,{level - 1}}} ', line):
                sections[name] = '\n'.join(lines)
                name, lines = None, []
            else:
                lines.append(line)
    if name is not None:
        sections[name] = '\n'.join(lines)
    return sections


def _tables(text: str) -> list[list[dict[str, str]]]:
    """Return every Markdown table of ``text`` as a list of rows (header -> cell)."""
    tables, block = [], []
    for line in text.splitlines() + ['']:
        if line.startswith('|'):
            block.append([cell.strip() for cell in line.strip().strip('|').split('|')])
            continue
        if len(block) > 2:
            header = [h.lower() for h in block[0]]
            tables.append([dict(zip(header, row, strict=True)) for row in block[2:]])
        block = []
    return tables


def _code(cell: str) -> str:
    """Return the first ``code`` span of a cell (or the cell itself)."""
    found = re.search(r'`([^`]*)`', cell)
    return found.group(1) if found else cell


@pytest.fixture(scope='module')
def contract() -> dict[str, str]:
    """Return the document's ``##`` sections."""
    assert CONTRACT_PATH.is_file(), f'{CONTRACT_PATH} is missing'
    return _sections(CONTRACT_PATH.read_text(), 2)


def _field_names(section: str) -> list[str]:
    """Return the field names (first column) of every table of a section."""
    return [_code(row['field']) for table in _tables(section) for row in table
            if 'field' in row]


def _subsection_fields(contract, section, subsection) -> set[str]:
    parts = _sections(contract[section], 3)
    assert subsection in parts, f'CONTRACT.md, {section}: no subsection {subsection!r}'
    return set(_field_names(parts[subsection]))


# -- the code ----------------------------------------------------------------------------

def _module(name: str) -> ast.Module:
    """Parse ``nodes/<name>.py``, or ``haptic_settle/<name>.py`` for a name with a slash."""
    path = NODES.parent / f'{name}.py' if '/' in name else NODES / f'{name}.py'
    return ast.parse(path.read_text())


def _node_name(tree: ast.Module) -> str:
    """Return the default ``node_name`` of the module's Node subclass ``__init__``."""
    for node in ast.walk(tree):
        if isinstance(node, ast.FunctionDef) and node.name == '__init__':
            args = node.args
            names = [a.arg for a in args.args]
            if 'node_name' in names:
                return ast.literal_eval(args.defaults[names.index('node_name') - len(names)])
    raise AssertionError('no node_name default found')


def _call_name(call: ast.Call) -> str:
    func = call.func
    return func.attr if isinstance(func, ast.Attribute) else getattr(func, 'id', '')


def _type(default) -> str:
    """Return the CONTRACT.md type of a parameter of this default."""
    if isinstance(default, list):
        return _ARRAY_TYPES[type(default[0])]
    return _SCALAR_TYPES[type(default)]


def declared_parameters(module: str) -> dict[str, dict]:
    """Every parameter a node module declares: type, default, range, status.

    The tables of its ``declare_parameters(node, table, live, defaults=...)`` calls: a
    default the call gives (it depends on the node) is the source text of its expression.
    """
    namespace = vars(importlib.import_module(f'haptic_settle.nodes.{module}'))
    tree = _module(module)
    found = {}
    for call in ast.walk(tree):
        if not (isinstance(call, ast.Call) and _call_name(call) == 'declare_parameters'):
            continue
        keywords = {k.arg: k.value for k in call.keywords}
        table = eval(ast.unparse(call.args[1]), namespace)  # noqa: S307
        live = call.args[2] if len(call.args) > 2 else keywords.get('live')
        live = eval(ast.unparse(live), namespace) if live else ()  # noqa: S307
        given = keywords.get('defaults')
        given = ({k.value: ast.unparse(v) for k, v in zip(given.keys, given.values, strict=True)}
                 if given else {})
        for spec in table:
            read_only = spec.name not in live
            found[spec.name] = {
                'type': _type(spec.default), 'default': given.get(spec.name, spec.default),
                'range': (spec.low, spec.high), 'read_only': read_only,
                'status': 'read-only' if read_only else 'live'}
    return found


def created_topics(module: str) -> set[tuple[str, str, str]]:
    """(topic, message type, 'pub' | 'sub') of every publisher and subscription."""
    found, tree = set(), _module(module)
    for call in ast.walk(tree):
        if isinstance(call, ast.Call) and _call_name(call) in ('create_publisher',
                                                               'create_subscription'):
            msgtype, topic = ast.unparse(call.args[0]), call.args[1]
            role = 'pub' if _call_name(call) == 'create_publisher' else 'sub'
            if not isinstance(topic, ast.Constant):   # a loop over (type, topic, ...) tuples
                found |= {(row.elts[1].value, ast.unparse(row.elts[0]), role)
                          for row in ast.walk(tree) if isinstance(row, ast.Tuple)
                          and len(row.elts) > 2 and isinstance(row.elts[1], ast.Constant)
                          and isinstance(row.elts[1].value, str)
                          and isinstance(row.elts[0], ast.Name)}
                continue
            # The wall picks its command type by command_interface.
            for kind in (('JointState', 'Float64MultiArray') if msgtype == 'command_type'
                         else (msgtype,)):
                found.add((ast.literal_eval(topic), kind, role))
    return found


def created_qos(module: str) -> dict[tuple[str, str], str]:
    """``(topic, 'pub' | 'sub') -> 'latched|volatile, depth N'`` of the module's endpoints.

    The QoS argument of every ``create_publisher``/``create_subscription`` call (or of the
    tuples a loop passes to it) that names a profile, as the table writes it.
    """
    namespace = vars(importlib.import_module(f'haptic_settle.nodes.{module}'))
    found, tree = {}, _module(module)

    def describe(name):
        profile = namespace[name]
        durability = ('latched' if profile.durability.name == 'TRANSIENT_LOCAL'
                      else 'volatile')
        return f'{durability}, depth {profile.depth}'

    for call in ast.walk(tree):
        if not (isinstance(call, ast.Call) and _call_name(call) in ('create_publisher',
                                                                    'create_subscription')):
            continue
        role = 'pub' if _call_name(call) == 'create_publisher' else 'sub'
        position = 2 if role == 'pub' else 3
        qos = call.args[position] if len(call.args) > position else None
        if isinstance(call.args[1], ast.Constant) and isinstance(qos, ast.Name):
            found[(call.args[1].value, role)] = describe(qos.id)
        elif not isinstance(call.args[1], ast.Constant):   # the tuples of a loop
            found.update({(row.elts[1].value, role): describe(row.elts[3].id)
                          for row in ast.walk(tree) if isinstance(row, ast.Tuple)
                          and len(row.elts) == 4 and isinstance(row.elts[1], ast.Constant)
                          and isinstance(row.elts[3], ast.Name)})
    return found


def _qos_by_node(cell: str) -> dict[str, str]:
    """``node -> 'latched|volatile, depth N'`` of a publishers or subscribers cell."""
    found, names = {}, []
    for name, durability, depth in re.findall(
            r'`([a-z_]+)`|\((latched|volatile), depth (\d+)', cell):
        if name:
            names.append(name)
        else:
            found.update(dict.fromkeys(names, f'{durability}, depth {depth}'))
            names = []
    return found


def dict_keys(module: str, function: str, variable: str) -> set[str]:
    """Return the string keys ``function`` gives the dictionary ``variable``.

    Those of its literal ``variable = {...}`` and of every ``variable['key'] = ...``.
    """
    keys = set()
    for node in ast.walk(_module(module)):
        if isinstance(node, ast.FunctionDef) and node.name == function:
            for assign in ast.walk(node):
                if isinstance(assign, ast.Return) and isinstance(assign.value, ast.Dict):
                    keys |= {k.value for k in assign.value.keys if isinstance(k, ast.Constant)}
                if not isinstance(assign, ast.Assign):
                    continue
                target = assign.targets[0]
                if isinstance(assign.value, ast.Dict) and ast.unparse(target) == variable:
                    keys |= {k.value for k in assign.value.keys if isinstance(k, ast.Constant)}
                elif (isinstance(target, ast.Subscript) and ast.unparse(target.value) == variable
                      and isinstance(target.slice, ast.Constant)):
                    keys.add(target.slice.value)
    assert keys, f'no {variable} = {{...}} in {module}.{function}'
    return keys


# -- parameters --------------------------------------------------------------------------

def _parse_cell(cell: str):
    """Return a cell's value: a literal, an expression of ``_EVAL_NAMES``, else its text."""
    text = _code(cell)
    if text in ('', '-'):
        return None
    try:
        return ast.literal_eval(text)
    except (ValueError, SyntaxError):
        pass
    try:
        return eval(text, {'__builtins__': {}, **_EVAL_NAMES})  # noqa: S307
    except (NameError, SyntaxError, TypeError):
        return text


def _documented_parameters(contract, node_name) -> dict[str, dict[str, str]]:
    nodes = _sections(contract['Parameters'], 3)
    heading = f'`{node_name}`'
    assert heading in nodes, f'CONTRACT.md, Parameters: no table for {heading}'
    rows = [row for table in _tables(nodes[heading]) for row in table]
    return {_code(row['parameter']): row for row in rows}


def _documented_range(cell: str) -> tuple:
    text = _code(cell)
    if text in ('', '-'):
        return None, None
    low, _, high = text.partition('..')
    return _parse_cell(f'`{low}`') if low else None, _parse_cell(f'`{high}`') if high else None


@pytest.mark.parametrize('module', NODE_FILES)
def test_every_declared_parameter_is_in_the_table_with_its_default_and_status(
        contract, module):
    declared = declared_parameters(module)
    assert declared, f'no parameters found in nodes/{module}.py (parser out of date?)'
    documented = _documented_parameters(contract, _node_name(_module(module)))
    assert sorted(documented) == sorted(declared), (
        f'{module}: in the code only {sorted(set(declared) - set(documented))}, '
        f'in CONTRACT.md only {sorted(set(documented) - set(declared))}')
    for name, entry in declared.items():
        row = documented[name]
        where = f'{module}.{name}'
        assert _code(row['type']) == entry['type'], where
        assert _parse_cell(row['default']) == entry['default'], (
            f'{where}: default {row["default"]} documented, {entry["default"]!r} declared')
        assert row['status'] == entry['status'], (
            f'{where}: {row["status"]} documented, {entry["status"]} declared')
        low, high = entry['range']
        documented_low, documented_high = _documented_range(row['range'])
        for bound, doc in ((low, documented_low), (high, documented_high)):
            # A bound that is another parameter's value is documented by that name.
            assert bound == doc, f'{where}: range {row["range"]} against {entry["range"]}'


def test_a_parameter_is_a_row_of_a_table():
    # One way to declare (nodes.common.declare_parameters over ParameterSpec tables): a new
    # parameter is a row of its node's table and of its table in CONTRACT.md, nothing else.
    for path in sorted((ROOT / 'haptic_settle').rglob('*.py')):
        calls = [ast.unparse(call.func) for call in ast.walk(ast.parse(path.read_text()))
                 if isinstance(call, ast.Call) and _call_name(call) == 'declare_parameter']
        expected = 2 if path == NODES / 'common.py' else 0   # a scalar, an array
        assert len(calls) == expected, f'{path}: declares outside a table: {calls}'


def test_the_parameter_rule_is_stated_with_the_live_parameters(contract):
    rule = contract['Parameters']
    assert 'read_only=True' in rule
    for module in NODE_FILES:
        for name, entry in declared_parameters(module).items():
            if entry['status'] == 'live':
                assert f'`{name}`' in rule.split('###')[0], (
                    f'{module}.{name} is live but the rule does not name it')


# -- topics ------------------------------------------------------------------------------

def test_every_topic_a_node_creates_is_in_the_topic_table_with_its_type_and_role(contract):
    rows = [row for table in _tables(contract['Topics']) for row in table]
    by_topic = {}
    for row in rows:
        by_topic.setdefault(_code(row['topic']), []).append(row)
    created = set()
    for module in NODE_FILES:
        node = _node_name(_module(module))
        for topic, msgtype, role in created_topics(module):
            created.add(topic)
            assert topic in by_topic, f'{module}: topic {topic} is not in CONTRACT.md, Topics'
            column = 'publishers' if role == 'pub' else 'subscribers'
            matching = [row for row in by_topic[topic]
                        if row['type'].split('/')[-1].strip('` ') == msgtype
                        and node in row[column]]
            assert matching, (f'{module}: {role} {topic} ({msgtype}) not listed with '
                              f'{node} under {column}')
    assert set(by_topic) == created, f'documented but never created: {set(by_topic) - created}'
    for module in NODE_FILES:
        node = _node_name(_module(module))
        for (topic, role), qos in created_qos(module).items():
            column = 'publishers' if role == 'pub' else 'subscribers'
            documented = {_qos_by_node(row[column]).get(node) for row in by_topic[topic]}
            assert qos in documented, (f'{module}: {role} {topic} is {qos}; CONTRACT.md, '
                                       f'Topics, says {documented - {None}}')
    nodes = {_node_name(_module(module)): module for module in NODE_FILES}
    for row in rows:
        topic, msgtype = _code(row['topic']), row['type'].split('/')[-1].strip('` ')
        for column, role in (('publishers', 'pub'), ('subscribers', 'sub')):
            for node in re.findall(r'`([a-z_]+)`', row[column]):
                if node in nodes:
                    assert (topic, msgtype, role) in created_topics(nodes[node]), (
                        f'CONTRACT.md lists {node} under {column} of {topic} ({msgtype})')


# -- JSON payloads -----------------------------------------------------------------------

def test_driver_status_fields_are_documented(contract):
    keys = dict_keys('loop/driver_clock', 'status', 'status') | {'previous_why', 'plant'}
    assert set(_field_names(contract['driver_status'])) == keys


def test_tick_stats_fields_are_documented(contract):
    keys = (dict_keys('loop/driver_status', 'stats', 'report')
            | dict_keys('loop/driver_clock', 'report', 'report'))
    assert set(_field_names(contract['tick_stats'])) == keys


def test_trial_results_fields_are_documented(contract):
    keys = dict_keys('analysis', '_on_trial', 'result')
    assert set(_field_names(contract['trial_results'])) == keys


def test_config_event_fields_are_documented(contract):
    documented = _subsection_fields(contract, 'The trials topic', 'config')
    assert {'event', 'node', 'started'} <= documented
    parameters = _documented_parameters(contract, 'experiment')
    assert {spec.name for spec in PARAMETERS} <= set(parameters) | documented


@pytest.fixture(scope='module')
def grid_run():
    """Run a grid on the in-process loop: settled, unstable and refused trials."""
    schedule = GridSchedule([0], [1000.0, 60000.0], [30.0, 150.0])
    runner = Runner(schedule, TrialSettings(period=PERIOD, intrinsic_delay_ticks=2),
                    lambda d: (300.0, 15.0))
    return SimLoop(runner).run()        # the loop's damping_limit is 100: B = 150 refused


def test_trial_records_of_a_run_have_exactly_the_documented_fields(contract, grid_run):
    documented = _subsection_fields(contract, 'The trials topic', 'trial')
    verdicts = {result.verdict for result in grid_run}
    assert verdicts == {'settled', 'unstable', 'refused'}, verdicts
    for result in grid_run:
        record = result.record()
        assert 'event' not in record, 'a trial record has no "event" key'
        assert set(record) == documented, (
            f'only in the run: {set(record) - documented}, '
            f'only in CONTRACT.md: {documented - set(record)}')


def test_every_verdict_is_documented(contract):
    section = contract['The trials topic']
    for verdict in Verdict:
        assert f'`{verdict}`' in section, verdict


def test_adaptive_reports_of_a_run_have_the_documented_fields(contract):
    schedule = AdaptiveSchedule([0], (300.0, 15.0), PERIOD, 0.02,
                                SearchSettings(patience=1, max_trials_per_delay=5))
    runner = Runner(schedule, TrialSettings(period=PERIOD, intrinsic_delay_ticks=2,
                                            trial_ticks=20000), lambda d: (300.0, 15.0))
    loop = SimLoop(runner)
    loop.run()
    assert loop.reports, 'the adaptive run made no report'
    rows = [row for table in _tables(_sections(contract['The trials topic'], 3)['adaptive'])
            for row in table]
    documented = {_code(row['field']) for row in rows}
    always = {_code(row['field']) for row in rows if row['present'] == 'always'}
    nested = {key: _subsection_fields(contract, 'The trials topic', f'adaptive.{key}')
              for key in ('predicted', 'measured', 'plant', 'identified')}
    for report in loop.reports:
        assert report['event'] == 'adaptive'
        assert always <= set(report) <= documented, set(report) ^ documented
        for key, fields in nested.items():
            if report.get(key) is not None:
                assert set(report[key]) == fields, (key, set(report[key]) ^ fields)
    assert any(set(report) == documented for report in loop.reports), (
        'no report of a finished search')


# -- the analysis results ---------------------------------------------------------------

def documented_fields(section: str, subsection: str) -> set[str]:
    """Return the fields CONTRACT.md documents in one subsection (for other test modules)."""
    return _subsection_fields(_sections(CONTRACT_PATH.read_text(), 2), section, subsection)


@pytest.fixture(scope='module')
def analyzed(tmp_path_factory):
    """Analyze a grid the in-process loop recorded on a damped joint (b = 3.8 Nms/rad).

    The identification's fields are checked where a test pays for it
    (test_identify.py: a minute or more of fitting).
    """
    path = tmp_path_factory.mktemp('results') / 'bag'
    record(path, {'mode': 'grid', 'grid_K_list': [400.0, 3800.0], 'grid_B_list': [1.0, 39.0],
                  'park_stiffness': 300.0, 'park_damping': 15.0}, damping=3.8)
    return analyze_bag(path, path.parent / 'analysis')


def check_fields(found: dict, documented: set[str], where: str) -> None:
    """Assert that a results.json object has exactly the documented fields."""
    assert set(found) == documented, (
        f'{where}: only in results.json: {set(found) - documented}, '
        f'only in CONTRACT.md: {documented - set(found)}')


def test_analysis_results_have_exactly_the_documented_fields(contract, analyzed):
    def check(found, subsection):
        check_fields(found, _subsection_fields(contract, 'Analysis results', subsection),
                     subsection)

    check(analyzed, 'top level')
    check(analyzed['plant'], 'plant')
    assert analyzed['identification'] is None
    assert [(m['model'], m['source']) for m in analyzed['models']] == [
        ('rigid', 'estimated'), ('rigid', 'configured')]
    for model in analyzed['models']:
        check(model, 'models')
    for delay in analyzed['delays']:
        check(delay, 'delays')
        (model,) = delay['models']                 # the estimated rigid one, selected
        check(model, 'delays.models')
    assert {t['verdict'] for t in analyzed['trials']} == {'settled', 'unstable'}
    for trial in analyzed['trials']:
        assert trial['disturbed'] is not None, trial   # audited: every timing field
        check(trial, 'trials')


# -- citations ---------------------------------------------------------------------------

def test_every_citation_names_a_section_of_the_contract(contract):
    cited = re.compile(r'docs/CONTRACT\.md(?:,\s*([A-Za-z_ ]+?))?[)`.,;:\n]')
    sources = [p for folder in ('haptic_settle', 'test', 'bench', 'launch')
               for p in (ROOT / folder).rglob('*.py') if p != Path(__file__).resolve()]
    citations = 0
    for path in sources:
        text = path.read_text()
        assert not re.search(r'\bCONTRACT\b(?!\.md)', text), f'{path}: a citation without the path'
        for match in cited.finditer(text):
            citations += 1
            if match.group(1):
                assert match.group(1).strip() in contract, (
                    f'{path}: cites section {match.group(1)!r}, not in CONTRACT.md')
    assert citations


def test_signals_and_exit_codes_are_the_runtimes(contract):
    section = contract['Signals and exit codes']
    rows = {_code(row['signal'].split(',')[0]): row['what the process does']
            for row in _tables(section)[0]}
    assert set(rows) == {s.name for s in (*runtime.STOP_SIGNALS[:1], runtime.STACKS_SIGNAL)}
    assert f'every {runtime.STOP_CHECK_S:g} s' in rows['SIGINT']
    assert f'{runtime.INTERRUPTED} (an experiment' in rows['SIGINT']
    assert f'within {runtime.TEARDOWN_TIMEOUT_S:g} s' in section
    assert f'Exit code {runtime.USAGE_ERROR} is' in section
