"""Looking up the markers of a visualization_msgs/MarkerArray in tests (test_markers, test_pack_viz)."""

from __future__ import annotations

from visualization_msgs.msg import Marker, MarkerArray


def by_key(array: MarkerArray) -> dict[tuple[str, int], Marker]:
    """(namespace, id) -> marker; fails if a key appears twice."""
    keys = [(m.ns, m.id) for m in array.markers]
    assert len(keys) == len(set(keys)), "a (namespace, id) key appears twice"
    return dict(zip(keys, array.markers, strict=True))


def rgba(marker: Marker) -> tuple[float, float, float, float]:
    """The marker's colour as (r, g, b, a)."""
    return (marker.color.r, marker.color.g, marker.color.b, marker.color.a)
