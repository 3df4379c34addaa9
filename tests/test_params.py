"""Parameter presets and the validation of TOML files."""

from __future__ import annotations

import pytest

from sitl_aircraft.params import ConfigError, load_params


def test_presets_load():
    m = load_params("martin2018")
    t = load_params("table1")
    assert m.mass == 349.7 and t.mass == 213.0
    assert t.propulsion.prop_radius == 1.58
    assert t.battery.capacity == pytest.approx(59.5 * 3.6e6, rel=1e-3)
    assert t.aero == m.aero  # only the printed differences change


def _write(tmp_path, text):
    f = tmp_path / "aircraft.toml"
    f.write_text(text)
    return f


def test_file_based_on_preset(tmp_path):
    p = load_params(_write(tmp_path, 'base = "martin2018"\nmass = 300.0\n[battery]\ninitial_soc = 0.5\n'))
    assert p.mass == 300.0 and p.battery.initial_soc == 0.5 and p.name == "aircraft"


@pytest.mark.parametrize(
    "text, key",
    [
        ('base = "martin2018"\nmas = 300.0\n', "mas"),
        ('base = "martin2018"\n[battery]\ncapacity = 1.0\n', "capacity"),
        ('base = "martin2018"\n[battery]\ninitial_soc = "half"\n', "battery.initial_soc"),
        ('base = "martin2018"\n[battery]\ninitial_soc = 1.5\n', "battery.initial_soc"),
        ('base = "martin2018"\n[limits]\nbank_max_deg = nan\n', "limits.bank_max_deg"),
        ('base = "martin2018"\n[aero]\ncl = [1, 2]\n', "aero.cl"),
        ('base = "martin2018"\n[solar]\npressure_scaled_airmass = 1\n', "solar.pressure_scaled_airmass"),
        ('base = "martin2018"\n[limits]\nh_min = 25000.0\n', "limits.h_min"),
        ("mass = 300.0\n", "missing key aero"),
        ('base = "nope"\n', "base"),
        ("mass = [\n", "not valid TOML"),
    ],
)
def test_bad_files_name_the_key(tmp_path, text, key):
    with pytest.raises(ConfigError, match=key.replace(".", r"\.").replace("[", r"\[")):
        load_params(_write(tmp_path, text))


def test_missing_source():
    with pytest.raises(ConfigError, match="no preset or file"):
        load_params("does-not-exist")
