"""Unit parsing and dimension algebra against known SI values."""
import math

import pytest

from nmc.units import Dim, UnitError, parse_unit

M, KG, S, A = (Dim.of(m=1), Dim.of(kg=1), Dim.of(s=1), Dim.of(A=1))


@pytest.mark.parametrize("text,scale,dim", [
    ("m", 1.0, M),
    ("mm", 1e-3, M),
    ("µm", 1e-6, M),
    ("ms", 1e-3, S),
    ("g", 1e-3, KG),
    ("kg", 1.0, KG),
    ("nA", 1e-9, A),
    ("N", 1.0, KG * M / S**2),
    ("N*m/rad", 1.0, KG * M**2 / S**2),
    ("m/s^2", 1.0, M / S**2),
    ("1/s", 1.0, Dim() / S),
    ("pps/nA", 1e9, Dim() / S / A),
    ("deg", math.pi / 180, Dim()),
    ("Hz", 1.0, Dim() / S),
    ("kN/m", 1e3, KG / S**2),
    ("min", 60.0, S),
    ("cd", 1.0, Dim.of(cd=1)),
    ("mm^-1", 1e3, Dim() / M),
])
def test_known_units(text, scale, dim):
    got_scale, got_dim = parse_unit(text)
    assert got_scale == pytest.approx(scale, rel=1e-15)
    assert got_dim == dim


def test_prefix_scale_is_exact():
    assert parse_unit("pps/nA")[0] == 1e9
    assert parse_unit("nA")[0] == 1e-9


@pytest.mark.parametrize("text,message", [
    ("furlong", "unknown unit 'furlong'"),
    ("m/", "cannot read unit 'm/'"),
    ("m**s", "cannot read unit 'm**s'"),
])
def test_bad_units(text, message):
    with pytest.raises(UnitError) as e:
        parse_unit(text)
    assert str(e.value) == message


@pytest.mark.parametrize("dim,text", [
    (KG * M / S**2, "N (force)"),
    (KG * M**2 / S**2, "N*m (torque or energy)"),
    (M / S, "m/s (velocity)"),
    (Dim() / S, "1/s (frequency)"),
    (Dim(), "dimensionless"),
    (KG / S**2, "N/m (stiffness)"),
])
def test_describe(dim, text):
    assert dim.describe() == text
