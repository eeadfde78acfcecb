"""The contact vocabulary: one definition of the kinds and statuses."""

from manipret.retargeting import pipeline
from manipret.scene.contacts import CONTACT_KINDS, CONTACT_STATUSES


def test_kinds_and_statuses():
    assert CONTACT_KINDS == ("manipulation", "support", "auxiliary")
    assert CONTACT_STATUSES == ("kept", "sacrificed", "ignored")
    # The pipeline's own tuple (until it uses the types) names the same kinds in the same order.
    assert tuple(pipeline.CONTACT_KINDS) == CONTACT_KINDS
