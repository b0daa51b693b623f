# Copyright 2026 The diffdrive_pid Authors
#
# Licensed under the Apache License, Version 2.0 (the "License");
# you may not use this file except in compliance with the License.
# You may obtain a copy of the License at
#
#     http://www.apache.org/licenses/LICENSE-2.0
#
# Unless required by applicable law or agreed to in writing, software
# distributed under the License is distributed on an "AS IS" BASIS,
# WITHOUT WARRANTIES OR CONDITIONS OF ANY KIND, either express or implied.
# See the License for the specific language governing permissions and
# limitations under the License.

"""Scenario sets: explicit lists, Latin hypercube samples, holdouts, aggregates, summaries."""

import json
from pathlib import Path

from diffdrive_pid.core.errors import UsageError
from diffdrive_pid.core.scenario import (config_dir, load_scenario, presets, read_yaml,
                                         scenario_from_dict)
from diffdrive_pid.core.scenario_set import (aggregate, apply_overrides, flatten, holdout_line,
                                             holdout_summary, load_scenario_set, parse_aggregate,
                                             ScenarioSet)
import numpy as np
import pytest
import yaml

SETS = Path(__file__).resolve().parents[1] / 'config' / 'scenario_sets'
MASSES = ['robot.mc', 'robot.mw', 'robot.m', 'robot.Im', 'robot.Iw', 'robot.Ic']


def write(tmp_path, data, name='set.yaml'):
    """Write ``data`` (a structure, or raw text) to a YAML file and return its path."""
    path = tmp_path / name
    path.write_text(data if isinstance(data, str) else yaml.safe_dump(data, sort_keys=False))
    return path


def sampled(size=8, seed=0, ranges=None, paths=None, holdout=None):
    """Return a set structure with a sample over ``ranges`` (a few robot keys by default)."""
    sample = {'size': size, 'seed': seed, 'ranges': ranges or {
        'robot.m': {'scale': [0.8, 1.2]},
        'robot.d': {'range': [0.05, 0.15]},
        'sampling.substeps': {'integers': [1, 4]},
    }}
    if paths is not None:
        sample['paths'] = paths
    data = {'sample': sample}
    if holdout is not None:
        data['holdout'] = holdout
    return data


def default_data():
    """Return the merged data of the default preset."""
    return read_yaml(config_dir() / 'presets' / 'default.yaml')


def column(scenarios, key):
    """Return the values of a dotted key, like ``robot.m``, over scenarios."""
    section, name = key.split('.')
    return np.array([getattr(getattr(s, section), name) for s in scenarios])


def strata(values, low, high):
    """Return the sorted stratum indices of ``values`` in ``len(values)`` strata of the range."""
    n = len(values)
    return sorted(np.floor((np.asarray(values) - low) / (high - low) * n).astype(int))


def test_flatten_and_apply_overrides():
    assert flatten({'robot': {'m': 2.0, 'R': 0.06}, 'initial_state': 'rest', 'sampling.dt': 1}) \
        == {'robot.m': 2.0, 'robot.R': 0.06, 'initial_state': 'rest', 'sampling.dt': 1}
    data = {'robot': {'m': 2.0, 'R': 0.05}, 'initial_state': 'matched'}
    out = apply_overrides(data, {'robot.m': 2.4, 'initial_state': 'rest', 'extra.a.b': 1,
                                 'robot': {'R': 0.06}})
    assert out == {'robot': {'m': 2.4, 'R': 0.06}, 'initial_state': 'rest',
                   'extra': {'a': {'b': 1}}}
    assert data == {'robot': {'m': 2.0, 'R': 0.05}, 'initial_state': 'matched'}  # unchanged
    with pytest.raises(UsageError, match='initial_state is not a section'):
        apply_overrides(data, {'initial_state.x': 1})
    with pytest.raises(UsageError, match='bad key'):
        apply_overrides(data, {'robot..m': 1})


def test_explicit_list_over_base_overrides_and_preset(tmp_path):
    path = write(tmp_path, {
        'base': {'overrides': {'robot': {'c': 0.001}, 'sampling.substeps': 2}},
        'scenarios': [{}, {'trajectory.shape': 'sine', 'robot.m': 2.4},
                      {'robot': {'R': 0.06}}],
    })
    scenario_set = load_scenario_set(path)
    assert isinstance(scenario_set, ScenarioSet)
    assert scenario_set.name == 'set' and scenario_set.preset == 'default'
    assert scenario_set.training_labels == ['nominal', 'sine m=2.4', 'R=0.06']
    assert scenario_set.training_overrides == [
        {}, {'trajectory.shape': 'sine', 'robot.m': 2.4}, {'robot.R': 0.06}]
    assert scenario_set.base_overrides == {'robot.c': 0.001, 'sampling.substeps': 2}
    assert scenario_set.holdout == [] and scenario_set.holdout_labels == []
    nominal, sine, wide = scenario_set.training
    assert all(s.robot.c == 0.001 and s.sampling.substeps == 2 for s in scenario_set.training)
    assert nominal.trajectory.shape == 'circle' and nominal.robot.m == 2.0
    assert sine.trajectory.shape == 'sine' and sine.robot.m == 2.4 and sine.robot.R == 0.05
    assert wide.robot.R == 0.06
    # The preset argument replaces base.preset; config_file is merged over the base.
    other = load_scenario_set(path, preset='paper_literal')
    assert other.preset == 'paper_literal'
    assert all(s.distance_error == 'unsigned' for s in other.training)
    user = write(tmp_path, {'robot': {'c': 0.002, 'k': 2.0}}, 'user.yaml')
    mine = load_scenario_set(path, config_file=user)
    assert all(s.robot.c == 0.002 and s.robot.k == 2.0 for s in mine.training)
    assert mine.training[1].robot.m == 2.4  # the scenario's own override still wins


def test_two_paths_example():
    scenario_set = load_scenario_set(SETS / 'two_paths.yaml')
    assert scenario_set.name == 'two_paths' and scenario_set.training_labels == ['circle', 'sine']
    assert scenario_set.training == [load_scenario(shape='circle'), load_scenario(shape='sine')]
    assert scenario_set.holdout == []
    assert load_scenario_set('two_paths').training == scenario_set.training  # by name


@pytest.mark.skipif('realistic' not in presets(), reason='needs the realistic preset')
def test_robust_default_example():
    scenario_set = load_scenario_set(SETS / 'robust_default.yaml')
    realistic = load_scenario('realistic')
    assert scenario_set.name == 'robust_default' and scenario_set.preset == 'realistic'
    assert len(scenario_set.training) == 16 and len(scenario_set.holdout) == 64
    for scenarios in (scenario_set.training, scenario_set.holdout):
        shapes = [s.trajectory.shape for s in scenarios]
        assert shapes == ['circle', 'sine'] * (len(scenarios) // 2)
        factor = column(scenarios, 'robot.m') / realistic.robot.m
        assert np.all((0.8 <= factor) & (factor <= 1.2))
        for key in MASSES[:-1]:
            assert column(scenarios, key) / getattr(realistic.robot, key.split('.')[1]) \
                == pytest.approx(factor)
        ratio = column(scenarios, 'robot.R') / realistic.robot.R
        assert np.all((0.95 <= ratio) & (ratio <= 1.05))
        for key, bound in (('x', 0.05), ('y', 0.05), ('theta', 0.1)):
            assert np.all(np.abs(column(scenarios, f'initial_offset.{key}')) <= bound)
        assert all(s.sensing.pose_noise_stddev == realistic.sensing.pose_noise_stddev
                   for s in scenarios)
    assert len(set(column(scenario_set.training, 'robot.R'))) == 8  # 8 points x 2 paths
    assert strata(column(scenario_set.training[::2], 'initial_offset.x'), -0.05, 0.05) \
        == list(range(8))
    assert strata(column(scenario_set.holdout[::2], 'initial_offset.theta'), -0.1, 0.1) \
        == list(range(32))
    json.dumps(scenario_set.to_dict())
    assert load_scenario_set(SETS / 'robust_default.yaml').training == scenario_set.training


def test_same_seed_same_scenarios_and_other_seed_differs(tmp_path):
    path = write(tmp_path, sampled(seed=3, holdout={'size': 5, 'seed': 4}))
    first, again = load_scenario_set(path), load_scenario_set(path)
    assert first.training == again.training and first.holdout == again.holdout
    assert first.training_overrides == again.training_overrides
    assert first.training_labels == again.training_labels
    other = load_scenario_set(write(tmp_path, sampled(seed=5, holdout={'size': 5, 'seed': 4}),
                                    'other.yaml'))
    assert other.holdout == first.holdout  # the holdout only depends on its own seed
    for key in ('robot.m', 'robot.d'):
        assert set(column(other.training, key)).isdisjoint(column(first.training, key))


def test_latin_hypercube_strata(tmp_path):
    ranges = {'robot.m': {'scale': [0.8, 1.2]}, 'robot.d': {'range': [0.05, 0.15]},
              'sampling.substeps': {'integers': [1, 10]}}
    scenario_set = load_scenario_set(write(tmp_path, sampled(size=10, ranges=ranges,
                                                             holdout={'size': 20})))
    for scenarios, n in ((scenario_set.training, 10), (scenario_set.holdout, 20)):
        assert len(scenarios) == n
        assert strata(column(scenarios, 'robot.m') / 2.0, 0.8, 1.2) == list(range(n))
        assert strata(column(scenarios, 'robot.d'), 0.05, 0.15) == list(range(n))
        substeps = column(scenarios, 'sampling.substeps')
        assert substeps.dtype.kind == 'i' and substeps.min() >= 1 and substeps.max() <= 10
    # Ten points over ten integers: each integer once (the integers stratify too).
    assert sorted(column(scenario_set.training, 'sampling.substeps')) == list(range(1, 11))
    assert sorted(column(scenario_set.holdout, 'sampling.substeps')) \
        == sorted(list(range(1, 11)) * 2)


def test_scale_multiplies_the_base_value(tmp_path):
    data = {'base': {'overrides': {'robot.m': 3.0}},
            'sample': {'size': 4, 'ranges': {'robot.m': {'scale': [2.0, 2.0]},
                                             'robot.R': {'scale': [0.5, 1.5]},
                                             'robot.I': {'scale': [0.5, 0.5]}}},
            'holdout': False}
    scenario_set = load_scenario_set(write(tmp_path, data))
    assert all(s.robot.m == 6.0 for s in scenario_set.training)
    nominal = load_scenario()
    assert all(s.robot.I == pytest.approx(0.5 * nominal.robot.inertia)  # None: the sum scales
               for s in scenario_set.training)
    factors = column(scenario_set.training, 'robot.R') / 0.05
    assert strata(factors, 0.5, 1.5) == list(range(4))
    for text, factor in zip(scenario_set.training_labels, factors):
        assert f'R*{factor:.3f}' in text and 'm*2.000' in text
    # The base of a scale is the value after the user's config file.
    user = write(tmp_path, {'robot': {'m': 1.0, 'R': 0.1}}, 'user.yaml')
    mine = load_scenario_set(write(tmp_path, data), config_file=user)
    assert all(s.robot.m == 2.0 for s in mine.training)
    assert column(mine.training, 'robot.R') == pytest.approx(factors * 0.1)


def test_group_keys_share_one_draw(tmp_path):
    ranges = {'masses': {'keys': MASSES, 'scale': [0.8, 1.2]}, 'robot.d': {'range': [0, 0.2]}}
    scenario_set = load_scenario_set(write(tmp_path, sampled(size=6, ranges=ranges)))
    nominal = load_scenario().robot
    factor = column(scenario_set.training, 'robot.m') / nominal.m
    assert strata(factor, 0.8, 1.2) == list(range(6))
    for key in MASSES[:-1]:
        assert column(scenario_set.training, key) / getattr(nominal, key.split('.')[1]) \
            == pytest.approx(factor, rel=1e-12)
    assert all(s.robot.Ic == 0.0 for s in scenario_set.training)  # 0 scales to 0
    for overrides, text, value in zip(scenario_set.training_overrides,
                                      scenario_set.training_labels, factor):
        assert set(MASSES) <= set(overrides) and text.startswith(f'masses*{value:.3f} d=')


def test_paths_run_every_point_on_each_shape(tmp_path):
    scenario_set = load_scenario_set(write(tmp_path, sampled(size=3, paths=['circle', 'sine'],
                                                             holdout={'size': 4})))
    for scenarios, overrides, labels, n in (
            (scenario_set.training, scenario_set.training_overrides,
             scenario_set.training_labels, 3),
            (scenario_set.holdout, scenario_set.holdout_overrides,
             scenario_set.holdout_labels, 4)):
        assert len(scenarios) == 2 * n
        assert [s.trajectory.shape for s in scenarios] == ['circle', 'sine'] * n
        for circle, sine in zip(overrides[::2], overrides[1::2]):
            assert circle.pop('trajectory.shape') == 'circle'
            assert sine.pop('trajectory.shape') == 'sine'
            assert circle == sine  # one point, two paths
        assert [text.split()[0] for text in labels] == ['circle', 'sine'] * n
        assert strata(column(scenarios[::2], 'robot.d'), 0.05, 0.15) == list(range(n))
    plain = load_scenario_set(write(tmp_path, sampled(size=3), 'plain.yaml'))
    assert all(s.trajectory.shape == 'circle' for s in plain.training)
    assert all('trajectory.shape' not in o for o in plain.training_overrides)


def test_holdout_has_its_own_seed_and_size_over_the_same_ranges(tmp_path):
    scenario_set = load_scenario_set(write(tmp_path, sampled(size=8)))
    assert len(scenario_set.training) == 8 and len(scenario_set.holdout) == 64  # default size
    explicit = load_scenario_set(write(tmp_path, sampled(size=8, holdout={'size': 64, 'seed': 1}),
                                       'explicit.yaml'))
    assert explicit.holdout == scenario_set.holdout  # default seed: sample.seed + 1
    for key, low, high in (('robot.m', 1.6, 2.4), ('robot.d', 0.05, 0.15)):
        train, held = column(scenario_set.training, key), column(scenario_set.holdout, key)
        assert set(train).isdisjoint(held)
        assert np.all((low <= held) & (held <= high))
        assert strata(held, low, high) == list(range(64))
    # A holdout of the training size with another seed is still another sample.
    same_size = load_scenario_set(write(tmp_path, sampled(size=8, holdout={'size': 8, 'seed': 9}),
                                        'same.yaml'))
    assert set(column(same_size.holdout, 'robot.m')).isdisjoint(
        column(same_size.training, 'robot.m'))
    none = load_scenario_set(write(tmp_path, {**sampled(size=2), 'holdout': False}, 'none.yaml'))
    assert none.holdout == [] and len(none.training) == 2


def test_explicit_scenarios_come_before_the_sample(tmp_path):
    data = {'name': 'mixed', 'scenarios': [{'trajectory.shape': 'sine'}], **sampled(size=2),
            'holdout': {'size': 1}}
    scenario_set = load_scenario_set(write(tmp_path, data))
    assert scenario_set.name == 'mixed'
    assert len(scenario_set.training) == 3 and len(scenario_set.holdout) == 1
    assert scenario_set.training_labels[0] == 'sine'
    assert scenario_set.training[0] == load_scenario(shape='sine')


def test_overrides_rebuild_the_scenarios_and_write_to_json(tmp_path):
    data = {'base': {'overrides': {'robot.c': 0.001}}, 'scenarios': [{'robot.m': 2.2}],
            **sampled(size=3, paths=['circle', 'sine'], holdout={'size': 2})}
    scenario_set = load_scenario_set(write(tmp_path, data))
    record = json.loads(json.dumps(scenario_set.to_dict()))
    assert record['name'] == 'set' and record['base_overrides'] == {'robot.c': 0.001}
    assert [e['label'] for e in record['training']] == scenario_set.training_labels
    base = apply_overrides(default_data(), record['base_overrides'])
    for kind in ('training', 'holdout'):
        rebuilt = [scenario_from_dict(apply_overrides(base, entry['overrides']))
                   for entry in record[kind]]
        assert rebuilt == getattr(scenario_set, kind)


LONG = 'x' * 500
BAD_SETS = [
    ({'scenarios': [{'robot.foo': 1}]}, ['scenarios[0]', 'unknown config key robot.foo']),
    ({'scenarios': [{}, {'robot': {'m': 'heavy'}}]}, ['scenarios[1]', 'robot.m']),
    ({'scenarios': [{'trajectory.shape': LONG}]}, ['scenarios[0]', 'trajectory']),
    ({'scenarios': ['circle']}, ['scenarios[0] must be a mapping']),
    ({'scenarios': {'trajectory.shape': 'sine'}}, ['scenarios must be a list']),
    ({'base': {'overrides': {'robot': {'foo': 1}}}, 'scenarios': [{}]},
     ['base.overrides', 'robot.foo']),
    ({'base': {'preset': 'nope'}, 'scenarios': [{}]}, ["unknown preset 'nope'"]),
    ({'base': {'presets': 'default'}, 'scenarios': [{}]}, ["base: unknown key 'presets'"]),
    ({'scenario': [{}]}, ["unknown key 'scenario'"]),
    ({}, ['empty scenario set']),
    ({'scenarios': []}, ['empty scenario set']),
    ('', ['empty scenario set']),
    ({'scenarios': [{}], 'holdout': {'size': 4}}, ['holdout needs a sample']),
    (sampled(ranges={'robot.foo': {'range': [0, 1]}}),
     ['sample.ranges.robot.foo', 'unknown config key robot.foo']),
    (sampled(ranges={'robot.foo': {'scale': [0.9, 1.1]}}),
     ['sample.ranges.robot.foo', 'unknown config key robot.foo']),
    (sampled(ranges={'g': {'keys': ['robot.m', 'robot.bar'], 'scale': [0.9, 1.1]}}),
     ['sample.ranges.g', 'robot.bar']),
    (sampled(ranges={'robot.m': {'range': [2.4, 1.6]}}),
     ['sample.ranges.robot.m.range', 'low 2.4 > high 1.6']),
    (sampled(ranges={'robot.m': {'scale': [1.2, 0.8]}}), ['robot.m', 'low 1.2 > high 0.8']),
    (sampled(ranges={'robot.mw': {'scale': [-0.5, 1.0]}}),
     ['sample.ranges.robot.mw', 'robot.mw would be -0.05', '> 0']),
    (sampled(ranges={'masses': {'keys': MASSES, 'scale': [-0.2, 1.2]}}),
     ['sample.ranges.masses', 'robot.mc would be -0.36', '> 0']),
    (sampled(ranges={'robot.R': {'scale': [0.0, 1.0]}}), ['robot.R would be 0', '> 0']),
    (sampled(ranges={'robot.Im': {'range': [-0.001, 0.001]}}), ['robot.Im would be -0.001']),
    (sampled(ranges={'robot.Ic': {'range': [-0.01, 0.01]}}), ['robot.Ic would be -0.01', '>= 0']),
    (sampled(ranges={'robot.L': {'range': [0.0, 0.1]}}), ['robot.L would be 0']),
    (sampled(ranges={'robot.m': {'range': ['light', 2.0]}}),
     ['sample.ranges.robot.m.range', "bounds must be numbers, got 'light'"]),
    (sampled(ranges={'robot.m': {'range': [1.0, None]}}), ['robot.m.range', 'numbers']),
    (sampled(ranges={'robot.m': {'range': 2.0}}), ['robot.m.range must be a list [low, high]']),
    (sampled(ranges={'robot.m': {'range': [1.0, 2.0, 3.0]}}), ['must be a list [low, high]']),
    (sampled(ranges={'sampling.substeps': {'integers': [1, 2.5]}}),
     ['sampling.substeps.integers', 'whole numbers']),
    (sampled(ranges={'robot.m': {'uniform': [1.6, 2.4]}}),
     ['sample.ranges.robot.m', "unknown range form 'uniform'"]),
    (sampled(ranges={'robot.m': {'scale': [0.9, 1.1], 'range': [1, 2]}}),
     ['sample.ranges.robot.m needs exactly one of']),
    (sampled(ranges={'robot.m': {}}), ['robot.m needs exactly one of']),
    (sampled(ranges={'robot.m': [0.8, 1.2]}), ['sample.ranges.robot.m must be a mapping']),
    (sampled(ranges={'trajectory.shape': {'scale': [1, 1]}}),
     ['trajectory.shape', 'is not a number']),
    (sampled(ranges={'g': {'keys': [], 'scale': [0.9, 1.1]}}), ['sample.ranges.g.keys']),
    (sampled(ranges={'g': {'keys': ['robot.m', 'robot.m'], 'scale': [1, 1]}}),
     ['sample.ranges.g.keys lists a key twice']),
    (sampled(ranges={'g': {'keys': ['robot.m'], 'scale': [1, 1]}, 'robot.m': {'scale': [1, 1]}}),
     ['robot.m is in both g and robot.m']),
    ({'sample': {'size': 4}}, ['sample.ranges must be a non-empty mapping']),
    ({'sample': {'size': 4, 'ranges': {}}}, ['sample.ranges must be a non-empty mapping']),
    ({'sample': {'size': 4, 'range': {}}}, ["sample: unknown key 'range'"]),
    (sampled(size=0), ['sample.size must be a positive integer, got 0']),
    (sampled(size=-2), ['sample.size must be a positive integer']),
    (sampled(size=2.5), ['sample.size must be a positive integer, got 2.5']),
    (sampled(size='ten'), ['sample.size', "'ten'"]),
    (sampled(size=True), ['sample.size must be a positive integer, got True']),
    ({'sample': {'ranges': {'robot.m': {'scale': [1, 1]}}}}, ['sample.size', 'got None']),
    (sampled(seed=-1), ['sample.seed must be an integer >= 0']),
    (sampled(seed=0.5), ['sample.seed']),
    (sampled(holdout={'size': 0}), ['holdout.size must be a positive integer, got 0']),
    (sampled(holdout={'size': -64}), ['holdout.size must be a positive integer']),
    (sampled(holdout={'size': 6.4}), ['holdout.size', '6.4']),
    (sampled(holdout={'size': 'many'}), ['holdout.size', "'many'"]),
    (sampled(holdout={'size': 4, 'seed': 0}), ['holdout.seed must differ from sample.seed']),
    (sampled(holdout={'size': 4, 'seed': 'x'}), ['holdout.seed']),
    (sampled(holdout={'size': 4, 'seeds': 2}), ["holdout: unknown key 'seeds'"]),
    (sampled(holdout=[4]), ['holdout must be a mapping']),
    (sampled(paths=['circle', 'triangle']), ['sample.paths', "'triangle'"]),
    (sampled(paths=['circle', 'circle']), ['sample.paths lists a shape twice']),
    (sampled(paths='circle'), ['sample.paths must be a non-empty list']),
    (sampled(paths=[]), ['sample.paths must be a non-empty list']),
    (sampled(paths=['circle'], ranges={'trajectory.shape': {'range': [0, 1]}}),
     ['sample.ranges.trajectory.shape: trajectory.shape is set by sample.paths']),
    (sampled(ranges={'robot.m': {'range': [1.0, 3.0]}, 'trajectory.t_end': {'range': [1, 5]}},
             paths=['circle', 'sine']),
     ['sample point 0 on circle: trajectory.t_end', 'whole number of samples']),
    ({**sampled(ranges={'trajectory.t_end': {'range': [1, 5]}}), 'scenarios': [{}, {}]},
     ['sample point 0: trajectory.t_end']),
    (sampled(ranges={'sampling.substeps': {'range': [0, 2]}}),
     ['sample.ranges.sampling.substeps at range bound 0: sampling.substeps']),
    ({'name': '', 'scenarios': [{}]}, ['name must be a non-empty string']),
    ('[1, 2]', ['must be a mapping']),
    ('scenarios: [{robot.m: 2\n', ['malformed YAML']),
]


@pytest.mark.parametrize('data, expected', BAD_SETS)
def test_bad_set_is_a_one_line_usage_error(tmp_path, data, expected):
    path = write(tmp_path, data)
    with pytest.raises(UsageError) as caught:
        load_scenario_set(path)
    message = str(caught.value)
    assert '\n' not in message and message.startswith(str(path))
    assert 'x' * 61 not in message and len(message) < 400
    for text in expected:
        assert text in message


def test_missing_set_file_and_bad_user_file(tmp_path):
    with pytest.raises(UsageError, match='no such file'):
        load_scenario_set(tmp_path / 'absent.yaml')
    path = write(tmp_path, {'scenarios': [{}]})
    user = write(tmp_path, {'robot': {'foo': 1}}, 'user.yaml')
    with pytest.raises(UsageError, match=r'user\.yaml: unknown config key robot\.foo'):
        load_scenario_set(path, config_file=user)


def test_aggregate_mean_worst_cvar():
    costs = np.array([[1.0, 2.0, 3.0, 4.0],
                      [4.0, 4.0, 0.0, 0.0],
                      [0.5, 9.0, 0.5, 0.5]])
    assert aggregate(costs, 'mean') == pytest.approx([2.5, 2.0, 2.625])
    assert aggregate(costs, 'worst') == pytest.approx([4.0, 4.0, 9.0])
    # cvar:0.5 of 4 scenarios: the mean of the worst ceil(2) = 2 costs.
    assert aggregate(costs, 'cvar:0.5') == pytest.approx([3.5, 4.0, 4.75])
    # ceil(0.3 * 4) = 2, ceil(0.75 * 4) = 3, ceil(0.01 * 4) = 1 (worst), cvar:1 is the mean.
    assert aggregate(costs, 'cvar:0.3') == pytest.approx([3.5, 4.0, 4.75])
    assert aggregate(costs, 'cvar:0.75') == pytest.approx([3.0, 8 / 3, 10 / 3])
    assert aggregate(costs, 'cvar:0.01') == pytest.approx(aggregate(costs, 'worst'))
    assert aggregate(costs, 'cvar:1') == pytest.approx(aggregate(costs, 'mean'))
    # 0.1 * 30 is 3.0000000000000004 in floats: still the worst 3, not 4.
    row = np.arange(30.0)[None, :]
    assert aggregate(row, 'cvar:0.1') == pytest.approx([28.0])
    assert aggregate(row, ' CVaR:0.1 ') == pytest.approx([28.0])
    spec = parse_aggregate('cvar:0.25')
    assert str(spec) == 'cvar:0.25' and parse_aggregate(str(spec)) == spec
    assert spec(costs) == pytest.approx(aggregate(costs, spec))
    assert str(parse_aggregate('mean')) == 'mean' and str(parse_aggregate('worst')) == 'worst'
    with pytest.raises(ValueError):
        aggregate(np.ones(3), 'mean')


def test_diverged_scenarios_dominate_every_aggregate():
    t_end = 5.0
    diverged_late = 1e6 * (2 - 4.9 / t_end)
    diverged_early = 1e6 * (2 - 1.0 / t_end)
    costs = np.array([[50.0] * 15 + [100.0],             # finite but poor everywhere
                      [0.001] * 15 + [diverged_late],    # good, but diverges once, late
                      [0.001] * 15 + [diverged_early],   # diverges once, early
                      [0.001] * 14 + [diverged_late] * 2])
    for how in ('mean', 'worst', 'cvar:0.1', 'cvar:0.5', 'cvar:1'):
        values = aggregate(costs, how)
        assert values[0] < values[1] < values[2], how
        assert values[0] < values[3], how
    assert aggregate(costs, 'mean')[1] < aggregate(costs, 'mean')[3]


@pytest.mark.parametrize('text', ['median', 'max', 'cvar', 'cvar:', 'cvar:0', 'cvar:-0.5',
                                  'cvar:1.5', 'cvar:x', 'cvar:nan', 'cvar:inf', '', None,
                                  'cvar:' + 'x' * 200])
def test_bad_aggregate_is_a_one_line_usage_error(text):
    with pytest.raises(UsageError) as caught:
        parse_aggregate(text)
    message = str(caught.value)
    assert '\n' not in message and 'x' * 61 not in message
    assert 'aggregate' in message or 'ALPHA' in message
    with pytest.raises(UsageError):
        aggregate(np.ones((2, 3)), text)


def test_holdout_summary_numbers():
    records = [
        {'diverged': False, 'mse': 0.5, 'peak_torque': 0.20},
        {'diverged': False, 'mse': 0.1, 'peak_torque': 0.25},
        {'diverged': True, 'mse': None, 'peak_torque': 9.0},  # diverged: left out
        {'diverged': False, 'mse': 0.4},                      # no peak_torque
        {'diverged': False, 'mse': 0.2, 'peak_torque': None},
        {'diverged': False, 'mse': 0.3, 'peak_torque': 0.15},
    ]
    summary = holdout_summary(records)
    outcomes = {'tracked': 0, 'lost': 0, 'limit_cycle': 0, 'diverged': 1, 'unknown': 5}
    assert summary.pop('outcomes') == outcomes  # no outcome in these records: unknown
    assert summary.pop('outcome_fractions') == pytest.approx(
        {key: count / 6 for key, count in outcomes.items()})
    assert summary == pytest.approx({
        'scenarios': 6, 'diverged_fraction': 1 / 6, 'mse_median': 0.3,
        'mse_p90': 0.46,  # 0.9 * (5 - 1) = 3.6: 0.4 + 0.6 (0.5 - 0.4)
        'mse_worst': 0.5, 'peak_torque_max': 0.25, 'cross_track_rms_median': None,
        'cross_track_rms_p90': None, 'cross_track_max_worst': None, 'failed': 6,
        'failed_fraction': 1.0, 'passed': False})
    summary = holdout_summary(records)
    json.dumps(summary)
    line = holdout_line(summary)
    assert '\n' not in line
    for text in ('6 scenarios', '16.7 % diverged', 'median 0.3', 'p90 0.46', 'worst 0.5',
                 'peak torque 0.25'):
        assert text in line
    assert holdout_summary([{'diverged': False, 'mse': 0.2}])['peak_torque_max'] is None


def test_holdout_summary_all_diverged_and_empty():
    summary = holdout_summary([{'diverged': True, 'mse': None, 'peak_torque': 1.0}] * 4)
    assert summary == {'scenarios': 4, 'diverged_fraction': 1.0, 'mse_median': None,
                       'mse_p90': None, 'mse_worst': None, 'peak_torque_max': None,
                       'cross_track_rms_median': None, 'cross_track_rms_p90': None,
                       'cross_track_max_worst': None,
                       'outcomes': {'tracked': 0, 'lost': 0, 'limit_cycle': 0, 'diverged': 4},
                       'outcome_fractions': {'tracked': 0.0, 'lost': 0.0, 'limit_cycle': 0.0,
                                             'diverged': 1.0},
                       'failed': 4, 'failed_fraction': 1.0, 'passed': False}
    assert holdout_line(summary) == 'holdout: 4 scenarios, 0 % tracked, 100 % diverged'
    empty = holdout_summary([])
    assert empty['scenarios'] == 0 and empty['diverged_fraction'] is None
    assert '\n' not in holdout_line(empty)


def test_a_sample_too_large_to_run_is_refused_before_any_draw(tmp_path):
    path = tmp_path / 'huge.yaml'
    path.write_text('sample: {size: 100000000, ranges: {robot.R: {scale: [0.9, 1.1]}}}\n')
    with pytest.raises(UsageError, match='sample.size must be at most 10,000, got 100000000'):
        load_scenario_set(path)
