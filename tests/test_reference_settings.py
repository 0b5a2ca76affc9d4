"""Bad soft-reference settings are the user's error: one line naming the key and value, exit 2."""

from __future__ import annotations

import pytest
from helpers import SMALL_SCENE, builtin

from shadowproof.harness import cli
from shadowproof.harness.run import runner
from shadowproof.reference import Reference
from shadowproof.reference.area import ReferenceSettingsError
from shadowproof.scenes.errors import UserError


def test_reference_settings_error_is_a_user_error():
    assert issubclass(ReferenceSettingsError, UserError)


@pytest.mark.parametrize(
    "overrides, message",
    [
        (dict(samples=0), r"reference\.samples \(--reference-samples\): 0 is not a positive count"),
        (
            dict(target_stderr=1.5),
            r"reference\.target_stderr \(--reference-stderr\): 1\.5 is not in",
        ),
        (
            dict(target_stderr=-0.1),
            r"reference\.target_stderr \(--reference-stderr\): -0\.1 is not",
        ),
    ],
)
def test_bad_overrides_name_the_key_and_the_value(overrides, message):
    scene = builtin("soft_contact", 16, 12)
    with pytest.raises(ReferenceSettingsError, match=message):
        Reference(cache=None, **overrides).frame(scene)


def test_bad_settings_reaching_the_run_are_one_line_and_exit_2(capsys, tmp_path, monkeypatch):
    """The CLI checks its flags first; a library caller's bad value still ends as one line."""
    scene = tmp_path / "small_box.toml"
    scene.write_text(SMALL_SCENE)
    real_run = runner.run
    monkeypatch.setattr(
        runner,
        "run",
        lambda plan, out, **kw: real_run(plan, out, **{**kw, "reference_samples": -3}),
    )
    out = tmp_path / "out"
    code = cli.main(["run", str(scene), "-o", str(out)])
    _, err = capsys.readouterr()
    assert code == 2
    errors = [line for line in err.splitlines() if line.startswith("shadowproof: error: ")]
    assert errors == [
        "shadowproof: error: reference.samples (--reference-samples): -3 is not "
        "a positive count; expected an integer >= 1"
    ]
    assert "Traceback" not in err
    assert not (out / "results.json").exists()
