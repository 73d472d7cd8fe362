"""docs/messages.md is current, and its catalogue is the graph's: every recorded topic with its type and QoS."""

from __future__ import annotations

import re
from pathlib import Path

from fishuav_msgs_py import docs
from fishuav_swarm.config import load_config
from fishuav_swarm.launch.graph import recorded_topics

ROOT = Path(__file__).resolve().parents[1]


def test_the_messages_page_is_current():
    assert (ROOT / "docs" / "messages.md").read_text() == docs.render(), \
        "run: python -m fishuav_msgs_py.docs --out docs/messages.md"


def pattern(name: str) -> re.Pattern:
    return re.compile("^" + re.escape(name).replace("<k>", r"\d+").replace("<j>", r"[1-9]\d*") + "$")


def test_every_topic_a_pack_run_records_is_in_the_catalogue_with_its_type_and_qos():
    config = load_config("pack", overrides={"swarm": {"n": 3}})
    seen = set()
    for name, msg_type, profile in recorded_topics(config):
        matches = [t for t in docs.CATALOGUE if pattern(t.name).match(name)]
        assert len(matches) == 1, name
        entry = matches[0]
        module, _, cls = entry.type.partition("/msg/")
        assert (msg_type.__module__.split(".")[0], msg_type.__name__) == (module, cls), name
        # the recorder reads the exchange with its reader profile (same policies, deeper history)
        assert entry.profile == profile or (profile == docs.qos.DURABLE_READER_QOS
                                            and entry.profile.durability == profile.durability), name
        seen.add(entry.name)
    assert {"/attacker/odom", "/attacker_<j>/odom", "/uav_<k>/odom", "/swarm/status"} <= seen


def test_the_record_tables_list_every_field():
    page = docs.render()
    for schema in (docs.records.SENSING, docs.records.EXCHANGE, docs.records.ESTIMATE, docs.records.STATUS):
        for label, _ in schema.fields:
            assert f"| `{label}` |" in page


def test_the_algorithms_page_is_current_and_names_the_main_rules():
    from fishuav_swarm import algorithms_docs  # noqa: PLC0415

    text = algorithms_docs.render()
    assert (ROOT / "docs" / "algorithms.md").read_text() == text, \
        "run: python -m fishuav_swarm.algorithms_docs --out docs/algorithms.md"
    for function in ("atc.combine_step", "zones.fleeing_velocity", "zones.pack_avoidance", "chase.assign_targets",
                     "chase.chase_velocity", "obstacles.avoid_obstacles"):
        assert f".{function}` |" in text, function
