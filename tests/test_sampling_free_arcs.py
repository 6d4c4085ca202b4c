"""The vectorised free-arc labelling (``label_paths``) equals a plain per-path loop written here."""
import numpy as np
import pytest

from torch_manifold.sampling.free_arcs import label_paths


def reference(keys, free, closed):
    """Per path, in row order: runs of free rows numbered from 0 (a closed loop's last run joins its first),
    the blocked runs as (first_row, end_row)."""
    label = np.full(len(keys), -1)
    path = np.zeros(len(keys), dtype=int)
    arcs, blocked = [], []
    for g, key in enumerate(sorted(set(keys.tolist()))):
        rows = [i for i in range(len(keys)) if keys[i] == key]
        path[rows] = g
        runs, stuck, cur, cur_b = [], [], None, None
        for i in rows:
            if free[i]:
                cur = cur or []
                cur.append(i)
                if cur_b:
                    stuck.append(cur_b)
                    cur_b = None
            else:
                cur_b = cur_b or []
                cur_b.append(i)
                if cur:
                    runs.append(cur)
                    cur = None
        runs += [cur] if cur else []
        stuck += [cur_b] if cur_b else []
        if closed[rows[0]] and len(runs) > 1 and free[rows[0]] and free[rows[-1]]:
            runs[0] = runs[0] + runs.pop()
        for k, run in enumerate(runs):
            label[run] = k
        arcs.append(len(runs))
        blocked += [(run[0], run[-1] + 1) for run in stuck]
    return label, path, np.array(arcs), blocked


@pytest.mark.parametrize("seed", range(8))
def test_label_paths_equals_the_plain_loop(seed):
    rng = np.random.default_rng(seed)
    N = int(rng.integers(1, 60))
    keys = rng.integers(0, 5, N) * 3  # interleaved paths, gaps in the keys
    free = rng.random(N) < rng.choice([0.2, 0.6, 0.95])
    closed = np.isin(keys, rng.choice(keys, 2))  # some paths are loops
    got, want = label_paths(keys, free, closed), reference(keys, free, closed)
    for a, b in zip(got[:3], want[:3]):
        np.testing.assert_array_equal(a, b)
    assert got[3] == want[3]


def test_a_closed_loop_free_at_both_ends_is_one_arc_across_the_seam():
    keys = np.zeros(7, dtype=int)
    free = np.array([1, 1, 0, 1, 0, 1, 1], dtype=bool)
    label, _, arcs, blocked = label_paths(keys, free, np.ones(7, dtype=bool))
    assert label.tolist() == [0, 0, -1, 1, -1, 0, 0] and arcs.tolist() == [2] and blocked == [(2, 3), (4, 5)]
    label, _, arcs, _ = label_paths(keys, free, np.zeros(7, dtype=bool))  # an open path: three arcs
    assert label.tolist() == [0, 0, -1, 1, -1, 2, 2] and arcs.tolist() == [3]
