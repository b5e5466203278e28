"""The sources.* keys of the one schema: every rule with its own error, the mapping to SourceOptions."""

from __future__ import annotations

import pytest

from flight_state_estimator import params as config
from flight_state_estimator.core.options import SourceOptions, setting
from flight_state_estimator.errors import ConfigError

RADAR = {
    'sources.names': ['radar_a'],
    'sources.radar_a.type': 'radar',
    'sources.radar_a.sigma': [3.0, 5e-4, 5e-4],
    'sources.radar_a.site': [10.0, 20.0, 3.0],
}


def check(flat: dict) -> dict:
    return config.validate([('f.yaml', flat)])


def test_a_radar_with_defaults_filled_in():
    values = check(RADAR)
    assert values['sources.radar_a.topic'] == '/radar_a'  # default /<name>
    assert values['sources.radar_a.estimate_bias'] == [False, False, False]
    assert values['sources.radar_a.lever_arm'] == [0.0, 0.0, 0.0]
    opts = config.estimator_options(values).sources
    assert opts == (
        SourceOptions(
            'radar_a', 'radar', '/radar_a', (3.0, 5e-4, 5e-4), (False,) * 3, site=(10.0, 20.0, 3.0)
        ),
    )


def test_imu_orientation_topic_defaults_to_the_imu_topic():
    values = check(
        {
            'sources.names': ['ahrs'],
            'sources.ahrs.type': 'imu_orientation',
            'topics.imu': '/a/imu',
            'sources.ahrs.sigma': [0.01, 0.01, 0.02],
        }
    )
    assert config.estimator_options(values).sources[0].topic == '/a/imu'


def test_keys_of_a_source_not_in_names():
    with pytest.raises(
        ConfigError,
        match=r"f.yaml: 'sources.radar_b.type': source 'radar_b' is not in "
        r"sources.names \['radar_a'\] \(did you mean 'radar_a'\?\)",
    ):
        check({**RADAR, 'sources.radar_b.type': 'radar'})


def test_source_names_must_be_identifiers_and_unique():
    with pytest.raises(ConfigError, match='source names must be lower-case identifiers'):
        check({'sources.names': ['Radar A']})
    with pytest.raises(ConfigError, match='other than names, map_origin, pose'):
        check({'sources.names': ['pose']})
    with pytest.raises(ConfigError, match="names a source twice: \\['gnss'\\]"):
        check({'sources.names': ['gnss', 'gnss']})


def test_type_is_required_and_suggested():
    with pytest.raises(ConfigError, match="'sources.radar_a.type' is required: one of pose, pose_covariance"):
        check({'sources.names': ['radar_a']})
    with pytest.raises(ConfigError, match="got 'rader' \\(did you mean 'radar'\\?\\)"):
        check({**RADAR, 'sources.radar_a.type': 'rader'})


def test_sigma_is_required_with_the_types_components():
    flat = dict(RADAR)
    del flat['sources.radar_a.sigma']
    with pytest.raises(
        ConfigError,
        match=r"'sources.radar_a.sigma' is required for type radar: 3 numbers >= 0 "
        r'\(range m, azimuth rad, elevation rad\)',
    ):
        check(flat)
    with pytest.raises(ConfigError, match=r"'sources.radar_a.sigma' must be 3 numbers >= 0 .*got \[1, 2\]"):
        check({**RADAR, 'sources.radar_a.sigma': [1, 2]})
    with pytest.raises(ConfigError, match=r"'sources.baro.sigma' must be 1 numbers >= 0 \(altitude m\)"):
        check({'sources.names': ['baro'], 'sources.baro.type': 'baro', 'sources.baro.sigma': [-1.0]})


def test_all_zero_sigma_is_refused():
    with pytest.raises(ConfigError, match="'sources.radar_a.sigma' is all 0: the source would not be used"):
        check({**RADAR, 'sources.radar_a.sigma': [0, 0, 0]})


def test_estimate_bias_has_one_flag_per_component():
    with pytest.raises(
        ConfigError,
        match=r"'sources.radar_a.estimate_bias' must be 3 booleans \(range, azimuth, "
        r'elevation\)',
    ):
        check({**RADAR, 'sources.radar_a.estimate_bias': [True]})


def test_unknown_field_suggests_the_fields_of_the_type():
    with pytest.raises(
        ConfigError,
        match=r"unknown key 'sources.radar_a.lever' \(did you mean "
        r"'sources.radar_a.lever_arm'\?\) \(fields of type radar: type, topic",
    ):
        check({**RADAR, 'sources.radar_a.lever': [0, 0, 0]})


def test_field_of_another_type_is_refused():
    with pytest.raises(
        ConfigError,
        match=r"'sources.radar_a.reference_pressure' does not apply to type radar "
        r'\(it applies to baro\)',
    ):
        check({**RADAR, 'sources.radar_a.reference_pressure': 101325.0})
    with pytest.raises(ConfigError, match="'sources.ahrs.lever_arm' does not apply to type imu_orientation"):
        check(
            {
                'sources.names': ['ahrs'],
                'sources.ahrs.type': 'imu_orientation',
                'sources.ahrs.sigma': [1, 1, 1],
                'sources.ahrs.lever_arm': [0, 0, 0],
            }
        )


def test_radar_needs_exactly_one_site():
    flat = dict(RADAR)
    del flat['sources.radar_a.site']
    with pytest.raises(
        ConfigError, match="type radar needs its antenna position: give 'sources.radar_a.site'"
    ):
        check(flat)
    with pytest.raises(ConfigError, match='not both'):
        check({**RADAR, 'sources.radar_a.site_geodetic': [47.0, 8.0, 400.0]})


def test_geodetic_values_are_checked():
    with pytest.raises(ConfigError, match=r"'sources.map_origin' must be \[latitude deg, longitude deg"):
        check({'sources.map_origin': [91.0, 0.0, 0.0]})
    flat = {**RADAR, 'sources.radar_a.site': [], 'sources.radar_a.site_geodetic': [47.0, 200.0, 0.0]}
    with pytest.raises(
        ConfigError, match=r"'sources.radar_a.site_geodetic' must be \[latitude deg in -90..90"
    ):
        check(flat)


def test_other_field_rules():
    base = {'sources.names': ['b'], 'sources.b.type': 'baro', 'sources.b.sigma': [0.5]}
    with pytest.raises(ConfigError, match="'sources.b.reference_pressure' must be a number > 0"):
        check({**base, 'sources.b.reference_pressure': 0})
    with pytest.raises(ConfigError, match="'sources.b.topic' must be a ROS topic name"):
        check({**base, 'sources.b.topic': 'no spaces'})
    with pytest.raises(ConfigError, match="'sources.b.zero_weight_windows' must be"):
        check({**base, 'sources.b.zero_weight_windows': [5.0, 1.0]})
    with pytest.raises(ConfigError, match="'sources.b.lever_arm' must be 3 numbers"):
        check({**base, 'sources.b.lever_arm': [0, 0]})
    with pytest.raises(ConfigError, match="'sources.g.sigma_from_covariance' must be true or false"):
        check(
            {
                'sources.names': ['g'],
                'sources.g.type': 'navsatfix',
                'sources.g.sigma': [1, 1, 1],
                'sources.g.sigma_from_covariance': 'yes',
            }
        )


def test_a_key_below_a_field_is_refused():
    with pytest.raises(ConfigError, match="'sources.radar_a.site.x' is not a source key"):
        check({**RADAR, 'sources.radar_a.site.x': 1.0})


def test_source_parameter_names_in_fixed_prior_and_initial_guess():
    values = check(
        {
            **RADAR,
            'parameters.fixed': ['radar_a_range_bias'],
            'prior.radar_a_azimuth_bias': [0.0, 0.01],
            'initial_guess.radar_a_elevation_bias': 0.001,
        }
    )
    options = config.estimator_options(values)
    assert options.fixed == ('radar_a_range_bias',) and options.prior == {'radar_a_azimuth_bias': (0.0, 0.01)}
    with pytest.raises(
        ConfigError,
        match=r"'parameters.fixed': parameter 'radar_a_height_bias' is no bias of a "
        r"configured source \(did you mean 'radar_a_\w+_bias'\?\)",
    ):
        check({**RADAR, 'parameters.fixed': ['radar_a_height_bias']})
    with pytest.raises(
        ConfigError,
        match="'prior.gnss_position_bias_x': parameter 'gnss_position_bias_x' is no "
        'bias of a configured source',
    ):
        check({**RADAR, 'prior.gnss_position_bias_x': [0.0, 1.0]})


def test_entry_by_key_knows_source_keys_for_the_node():
    entry = config.entry_by_key('sources.radar_a.sigma')
    assert (
        isinstance(entry, config.DynamicEntry) and entry.rule() == 'one number >= 0 per component of the type'
    )
    assert isinstance(config.entry_by_key('prior.radar_a_range_bias'), config.DynamicEntry)
    assert config.entry_by_key('sources.radar_a.nonsense') is None


def test_the_shipped_multi_source_config():
    opts = config.load_settings('multi_source').estimator
    assert [s.name for s in opts.sources] == ['radar_a', 'radar_b', 'baro', 'radalt', 'gnss', 'ahrs']
    assert opts.map_origin == (47.2, 8.5, 450.0)
    baro = opts.sources[2]
    assert (baro.reference_pressure, baro.origin_altitude, baro.estimate_bias) == (101800.0, 400.0, (True,))
    assert opts.sources[4].lever_arm == (0.3, 0.0, 0.25) and opts.sources[5].topic == '/imu'
    assert not any(opts.pose.position_sigma) and not any(opts.pose.attitude_sigma)


def test_printed_config_reads_back(tmp_path):
    values = check(RADAR)
    path = tmp_path / 'printed.yaml'
    path.write_text(config.to_params_yaml(values))
    assert config.validate([('printed', config.read_params_file(path))]) == values


def test_a_setting_reads_back_from_the_options_under_its_key():
    """``options.setting`` (the gate's fixes compare against it) inverts the flat keys, sources too."""
    values = check({**RADAR, 'sources.radar_a.estimate_delay': True, 'segments.bias_model': 'shared'})
    options = config.estimator_options(values)
    for key in ('sources.radar_a.estimate_delay', 'sources.radar_a.estimate_bias', 'segments.bias_model',
                'solver.noise', 'imu.gyro_noise_density', 'pose.attitude_model', 'air_data.estimate_delay'):
        value = setting(options, key)
        assert (list(value) if isinstance(value, tuple) else value) == values[key], key
    assert setting(options, 'sources.nothing.sigma') is None and setting(options, 'topics.imu') is None

