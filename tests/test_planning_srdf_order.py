"""A disabled SRDF pair is a pair of links, in whichever order the file writes it (issue 32, item 1).

MoveIt's setup assistant writes ``<disable_collisions link1= link2=>`` in any order; the planners' checker must
leave such a pair out just as it does the same pair written in chain order. Reference: the pair's own signed
distance at a configuration where the hand is folded onto link 1 (the bare model's closest pair there).
"""
import pytest
import torch

from torch_manifold import robots
from torch_manifold.collision import CollisionModel

FOLDED = torch.tensor([[0.0, 0.3, 0.0, -2.9, 0.0, 0.4, 0.0]], dtype=torch.float64)  # hand onto link 1
PAIR = ("panda_link1", "panda_hand")  # chain order: link 1 comes first


def _srdf(a: str, b: str) -> str:
    return f'<robot name="p"><disable_collisions link1="{a}" link2="{b}" reason="Never"/></robot>'


@pytest.fixture(scope="module")
def models():
    panda = robots.load("panda")
    return {name: CollisionModel.from_task(panda, srdf=srdf) for name, srdf in
            (("bare", None), ("in order", _srdf(*PAIR)), ("reversed", _srdf(*PAIR[::-1])))}


def test_a_pair_written_in_reverse_chain_order_is_disabled_like_the_same_pair_in_order(models):
    bare, in_order, reverse = models["bare"], models["in order"], models["reversed"]
    assert PAIR in bare.self_pairs and "panda_link1 - panda_hand" in bare.explain(FOLDED)[0]  # the case matters
    for m in (in_order, reverse):
        assert PAIR not in m.self_pairs and PAIR[::-1] not in m.self_pairs
        assert PAIR in m.excluded_pairs and m.excluded_pairs[PAIR] not in ("adjacent", "same body")
        assert set(m.self_pairs) == set(bare.self_pairs) - {PAIR}
    assert in_order.excluded_pairs[PAIR] == reverse.excluded_pairs[PAIR]  # excluded for the same reason
    d_in, d_rev = in_order.distances(FOLDED).self_, reverse.distances(FOLDED).self_
    assert torch.equal(d_in, d_rev) and float(d_rev[0]) > float(bare.distances(FOLDED).self_[0])
    assert "panda_link1 - panda_hand" not in reverse.explain(FOLDED)[0]

