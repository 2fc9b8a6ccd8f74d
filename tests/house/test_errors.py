"""One error tree: at most three roots, every exception class rig defines under them, exit codes
chosen by class, and a bug (a numpy error among them) never read as bad input."""
from __future__ import annotations

import builtins
import importlib
import inspect
import pkgutil

import numpy as np
import pytest

from ground import errors
from rig.cli import info
from rig.cli.common import EXIT_BAD_INPUT, EXIT_FAILURE, error_code
from rig.cli.main import main

PACKAGES = ("ground", "rig", "drivers", "estimator", "simulators")
BUILT_IN = {value for value in vars(builtins).values() if isinstance(value, type)}


def exception_classes() -> list[type[BaseException]]:
    """Every exception class defined in a first-party module (each module imported; `__main__`s aside)."""
    found = {}
    for top in PACKAGES:
        package = importlib.import_module(top)
        names = [top] + [m.name for m in pkgutil.walk_packages(package.__path__, f"{top}.")]
        for name in names:
            if name.rsplit(".", 1)[-1] == "__main__":
                continue
            module = importlib.import_module(name)
            for _, cls in inspect.getmembers(module, inspect.isclass):
                if issubclass(cls, BaseException) and cls.__module__ == name:
                    found[f"{name}.{cls.__qualname__}"] = cls
    return [found[k] for k in sorted(found)]


CLASSES = exception_classes()


def test_at_most_three_roots_and_everything_derives_from_them():
    roots = [cls for cls in CLASSES if all(base in BUILT_IN for base in cls.__bases__)]
    assert [f"{c.__module__}.{c.__qualname__}" for c in roots] == ["ground.errors.RigError"]
    assert len(CLASSES) > 25  # the walk saw the classes of drivers, estimator, simulators and rig
    assert all(issubclass(cls, errors.RigError) for cls in CLASSES)


@pytest.mark.parametrize("cls", CLASSES, ids=lambda c: f"{c.__module__}.{c.__qualname__}")
def test_each_class_has_its_exit_code(cls):
    expected = EXIT_BAD_INPUT if issubclass(cls, errors.BadInput) and not issubclass(cls, errors.DeviceError) \
        else EXIT_FAILURE
    assert error_code(cls.__new__(cls)) == expected


def test_named_classes_map_as_documented():
    from drivers.interfaces import CameraError, LimitError, StageError
    from drivers.pi_gcs.gcs import GCSLimitError, GCSTimeout
    from rig.log.reader import LogError
    from rig.run.field_of_view import FieldOfViewError
    from rig.run.protocol import ProtocolError

    codes = {cls: error_code(cls("x")) for cls in (LimitError, LogError, FieldOfViewError, ProtocolError,
                                                   StageError, CameraError, GCSTimeout)}
    assert codes == {LimitError: 2, LogError: 2, FieldOfViewError: 2, ProtocolError: 2,
                     StageError: 1, CameraError: 1, GCSTimeout: 1}
    assert error_code(GCSLimitError(7, "out of limits", "MOV")) == EXIT_FAILURE  # the device refused it
    assert issubclass(FieldOfViewError, ProtocolError)  # no conversion through str() on the way up


def test_built_in_errors_are_bugs_not_bad_input():
    singular = None
    try:
        np.linalg.inv(np.zeros((2, 2)))
    except np.linalg.LinAlgError as exc:  # a ValueError: it used to read as bad input
        singular = exc
    assert isinstance(singular, ValueError)
    assert error_code(singular) == error_code(ValueError("x")) == error_code(KeyError("x")) == EXIT_FAILURE
    assert error_code(FileNotFoundError("x.mcap")) == EXIT_BAD_INPUT


def test_a_numpy_error_inside_a_command_exits_1_with_a_traceback_hint(monkeypatch, capsys, tmp_path):
    def broken(path):
        return np.linalg.inv(np.zeros((2, 2)))

    monkeypatch.setattr(info, "open_log", broken)
    assert main(["info", str(tmp_path / "a.mcap")]) == EXIT_FAILURE
    err = capsys.readouterr().err
    assert "internal error: LinAlgError: Singular matrix" in err and "--debug" in err


def test_bad_input_inside_a_command_exits_2_in_one_line(capsys, tmp_path):
    (tmp_path / "a.mcap").write_bytes(b"not an mcap file at all")
    assert main(["info", str(tmp_path / "a.mcap")]) == EXIT_BAD_INPUT
    err = capsys.readouterr().err
    assert err.startswith("rig: error: ") and "internal" not in err and err.count("\n") == 1


def test_an_unknown_setting_is_typed_not_matched_on_its_message():
    from estimator.registry import make_estimator

    with pytest.raises(errors.UnknownSetting, match="no_such_setting"):
        make_estimator("smo", "translation", no_such_setting=1.0)
