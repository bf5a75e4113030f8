"""The backbone registry (``perception.backbones``): built once, extended by the user."""

import pytest

from drake_hiergrasp.errors import BackboneError
from drake_hiergrasp.perception import backbones
from drake_hiergrasp.perception.backbones import (
    BACKBONES,
    SqueezeNet11,
    make_backbone,
    register_backbone,
)


def test_registry_holds_the_built_in_backbones_and_make_backbone_leaves_it_alone():
    before = dict(BACKBONES)
    assert {"squeezenet1_1", "vgg19", "alexnet"} <= set(before)
    with pytest.raises(BackboneError, match="unknown backbone 'nope'; choose from"):
        make_backbone("nope")
    assert BACKBONES == before


def test_a_registered_backbone_is_made_by_name():
    def early(roles=("fire6", "fire7", "fire8"), weights=None):
        return SqueezeNet11(roles, weights)

    register_backbone("test_squeezenet_early", early)
    try:
        net = make_backbone("test_squeezenet_early")
        assert isinstance(net, SqueezeNet11) and net.roles == ("fire6", "fire7", "fire8")
        with pytest.raises(BackboneError, match="registered already"):
            register_backbone("test_squeezenet_early", early)
        register_backbone("test_squeezenet_early", SqueezeNet11, replace=True)
        assert make_backbone("test_squeezenet_early").roles == ("fire7", "fire8", "fire9")
    finally:
        del backbones.BACKBONES["test_squeezenet_early"]
