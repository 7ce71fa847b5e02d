"""The package's public names: everything in ``sb3_mo2.__all__`` resolves, lazily, to the object it names."""

from __future__ import annotations

import importlib

import pytest

import sb3_mo2


@pytest.mark.parametrize("name", sb3_mo2.__all__)
def test_every_public_name_resolves(name):
    value = getattr(sb3_mo2, name)
    module = sb3_mo2._LAZY_EXPORTS.get(name)
    if module is not None:  # the lazy export is the defining module's own object
        assert value is getattr(importlib.import_module(module), name)
    assert name in dir(sb3_mo2)


def test_unknown_name_is_a_clear_attribute_error():
    with pytest.raises(AttributeError, match="no attribute 'NotAThing'"):
        sb3_mo2.NotAThing  # noqa: B018
