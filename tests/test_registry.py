"""analyzer.registry.Registry and the plugin families declared with it."""

from __future__ import annotations

import pytest

from analyzer.detect.base import Detector
from analyzer.detect.registry import DETECTORS, build_detector
from analyzer.errors import ConfigError
from analyzer.registry import Registry
from analyzer.reid.descriptors import DESCRIPTORS, AppearanceDescriptor, build_descriptor
from analyzer.sources import SOURCES
from analyzer.track.base import MotionCompensator
from analyzer.track.cmc import CMC_NAMES, COMPENSATORS, build_compensator


def test_registry_lookup_errors_and_double_registration() -> None:
    reg: Registry[int] = Registry("widget", "table.type")
    reg.add("a", 1)

    @reg.register("b")
    def _two() -> int:
        return 2

    reg.register_lazy("c", "math:pi")
    assert reg.names() == ("a", "b", "c") and "c" in reg and list(reg) == ["a", "b", "c"]
    assert reg.get("a") == 1 and reg.get("c") == pytest.approx(3.14159, abs=1e-5)
    with pytest.raises(ConfigError) as err:
        reg.get("zz", "x.type")
    assert str(err.value) == "x.type: unknown widget 'zz'; one of a, b, c"
    with pytest.raises(ConfigError, match="^table.type: "):
        reg.get(None)
    with pytest.raises(ValueError, match="registered twice"):
        reg.add("c", 3)


def test_a_lazy_entry_whose_import_fails_stays_registered() -> None:
    reg: Registry[int] = Registry("widget", "t")
    reg.register_lazy("broken", "analyzer.no_such_module:build")
    for _ in range(2):  # the second lookup fails the same way, not as an unknown name
        with pytest.raises(ModuleNotFoundError):
            reg.get("broken")
    assert "broken" in reg


def test_families_and_their_typed_builders() -> None:
    assert set(DETECTORS.names()) == {"hotspot", "haar", "hog", "onnx", "fusion", "cascade", "hybrid"}
    assert set(COMPENSATORS.names()) == set(CMC_NAMES)
    assert set(DESCRIPTORS.names()) == {"stats", "hog", "centrist", "onnx"}
    assert set(SOURCES.names()) == {"bag", "images", "stills", "video"}
    assert isinstance(build_detector({"type": "hotspot"}), Detector)
    assert isinstance(build_descriptor({}), AppearanceDescriptor)
    for name in CMC_NAMES:
        compensator: MotionCompensator = build_compensator(name)
        assert compensator.name == name
    with pytest.raises(ConfigError, match=r"^detect\.type: unknown detector 'yolo'"):
        build_detector({"type": "yolo"})
    with pytest.raises(ConfigError, match=r"^track\.cmc: unknown motion compensation 'gyro'"):
        build_compensator("gyro")
    with pytest.raises(ConfigError, match=r"^reid\.descriptor\.type: unknown descriptor 'sift'"):
        build_descriptor({"type": "sift"})
