"""The study config's [stimulus] names a light-field sequence and what the injected latency
applies to (issue 17): parsed, resolved against the config's folder, refused in one line
naming the key on a bad value, and a study without these keys keeps its dict and hash."""

from __future__ import annotations

import pytest

from protocols.config import ConfigError, StimulusConfig, StudyConfig, load_study


def _write(tmp_path, text):
    p = tmp_path / "study.toml"
    p.write_text(text)
    return p


def test_sequence_keys_parse_and_round_trip(tmp_path):
    cfg = load_study(_write(tmp_path, """
[stimulus]
sequence = "spin"
fps = "30000/1001"
content_policy = "blend"
latency_applies = "content"

[[conditions]]
name = "both"
stimulus = { latency_applies = "both" }
"""))
    st = cfg.stimulus
    assert (st.sequence, st.fps, st.content_policy, st.latency_applies) == (
        "spin", "30000/1001", "blend", "content")
    assert st.sequence_path() == str(tmp_path / "spin")
    assert st.latency_split_ns(5_000_000) == (0, 5_000_000)
    cond = cfg.conditions[0].stimulus
    assert cond is not None and cond.latency_applies == "both" and cond.sequence == "spin"
    assert cond.latency_split_ns(7) == (7, 7)
    assert StimulusConfig(sequence="s").latency_split_ns(7) == (7, 0)
    back = StudyConfig.from_dict(cfg.to_dict())
    assert back.stimulus == st and back.conditions[0].stimulus == cond


def test_a_study_without_them_keeps_its_dict(tmp_path):
    st = StimulusConfig(lightfield="views.npy")
    assert st.to_dict() == {"lightfield": "views.npy", "pattern": "*.png",
                            "camera_spacing_m": None}
    assert "stimulus" not in StudyConfig().to_dict()


@pytest.mark.parametrize(("body", "key"), [
    ('sequence = "s"\ncontent_policy = "nearest"', "stimulus.content_policy"),
    ('sequence = "s"\nlatency_applies = "scene"', "stimulus.latency_applies"),
    ('sequence = "s"\nfps = "30/0"', "stimulus.fps"),
    ('sequence = "s"\nfps = -2', "stimulus.fps"),
    ('sequence = 3', "stimulus.sequence"),
    ('sequence = "s"\nlightfield = "v.npy"', "lightfield or sequence"),
    ('latency_applies = "content"', "go with stimulus.sequence"),
    ('sequence = "s"\ncontent_latency = 3', "unknown key 'content_latency'"),
])
def test_bad_values_are_one_line_naming_the_key(tmp_path, body, key):
    with pytest.raises(ConfigError) as e:
        load_study(_write(tmp_path, f"[stimulus]\n{body}\n"))
    msg = str(e.value)
    assert key in msg and "\n" not in msg and "study.toml" in msg
