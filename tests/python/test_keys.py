"""The Python client's key expressions and stream list against their source, proto/src/keys.rs,
and the stream messages against the schema: they cannot drift apart unnoticed."""

from __future__ import annotations

import re

import pytest

import paths
import skillctl

KEYS_RS = paths.REPO / "proto" / "src" / "keys.rs"


def rust_fn_body(source: str, name: str) -> str:
    """The text of `fn <name>` up to the next `fn` (enough for the small match functions)."""
    m = re.search(rf"fn {name}\b.*?(?=\n\s*(?:pub )?(?:const )?fn |\Z)", source, re.S)
    assert m, f"fn {name} not found in {KEYS_RS}"
    return m.group(0)


@pytest.fixture(scope="module")
def keys_rs() -> str:
    return KEYS_RS.read_text()


def test_the_streams_are_those_of_keys_rs_in_order(keys_rs):
    variants = re.search(r"pub const ALL: \[Stream; \d+\] = \[(.*?)\];", keys_rs, re.S)
    assert variants, "Stream::ALL not found"
    order = re.findall(r"Stream::(\w+)", variants.group(1))
    chunks = dict(re.findall(r'Stream::(\w+) => "(\w+)"', rust_fn_body(keys_rs, "chunk")))
    assert [chunks[v] for v in order] == list(skillctl.STREAMS)


def test_each_stream_carries_the_message_keys_rs_names(keys_rs):
    body = rust_fn_body(keys_rs, "message_name")
    chunks = dict(re.findall(r'Stream::(\w+) => "(\w+)"', rust_fn_body(keys_rs, "chunk")))
    messages = {}
    for variants, message in re.findall(r"((?:Stream::\w+\s*\|?\s*)+)=> \"([\w.]+)\"", body):
        for v in re.findall(r"Stream::(\w+)", variants):
            messages[chunks[v]] = message
    assert messages == {s: f"{skillctl.PACKAGE}.{m}" for s, m in skillctl.STREAMS.items()}


def test_every_stream_message_is_in_the_schema():
    pool = skillctl.schema().DESCRIPTOR
    assert pool.package == skillctl.PACKAGE
    for stream, message in skillctl.STREAMS.items():
        assert message in pool.message_types_by_name, f"{stream}: {message} not in the schema"
        full_name = skillctl.message_class(stream).DESCRIPTOR.full_name
        assert full_name == f"{skillctl.PACKAGE}.{message}"


def test_key_expressions_are_spelled_as_in_keys_rs(keys_rs):
    assert re.search(rf'pub const ROOT: &str = "{skillctl.KEY_ROOT}";', keys_rs)
    # The format strings of RobotKeys, with the robot id and role filled in as Rust does.
    formats = dict(re.findall(r"pub fn (\w+)\(&self[^)]*\) -> String \{\s*format!\(\"([^\"]+)\"",
                              keys_rs))
    assert set(formats) == {"stream", "journal", "viz", "query", "alive", "alive_any"}, formats

    def rust(fmt: str, robot: str, last: str = "") -> str:
        return fmt.replace("{ROOT}", skillctl.KEY_ROOT).replace("{}", robot, 1) \
                  .replace("{}", last).replace("{role}", last).replace("{view}", last)

    keys = skillctl.RobotKeys("lwr-1")
    for stream in skillctl.STREAMS:
        assert keys.stream(stream) == rust(formats["stream"], "lwr-1", stream)
    assert keys.query() == rust(formats["query"], "lwr-1")
    assert keys.journal() == rust(formats["journal"], "lwr-1")
    assert keys.viz("tf") == rust(formats["viz"], "lwr-1", "tf")
    assert keys.alive("bridge") == rust(formats["alive"], "lwr-1", "bridge")
    assert keys.alive_any() == rust(formats["alive_any"], "lwr-1")


@pytest.mark.parametrize("bad", ["", "a/b", "*", "a**", "x$y", "a?b", "a#b", "x" * 65])
def test_robot_ids_with_key_syntax_are_refused_as_in_keys_rs(bad):
    with pytest.raises(ValueError):
        skillctl.RobotKeys(bad)


def test_unknown_streams_are_refused():
    with pytest.raises(ValueError):
        skillctl.RobotKeys("lwr").stream("joint_plans")
