import numpy as np
import pytest

from cogvla_jax.catten import GROUP_ID, AttentionRuleViolation, SeqLayout, build_mask, rule_matrix, verify

LAYOUT = SeqLayout(num_visual=4, num_proprio=1, num_prompt=5, num_action=6)


def _valid(batch=2):
    v = np.ones((batch, LAYOUT.length), bool)
    p = LAYOUT.span("prompt")
    v[0, p.start:p.start + 2] = False  # left padding of the prompt bucket
    v[1, p.start:p.start + 4] = False
    return v


@pytest.mark.parametrize("mode", ["catten", "causal", "bidirectional"])
def test_built_mask_verifies(mode):
    valid = _valid()
    mask = np.asarray(build_mask(LAYOUT.group_ids(), valid, mode))
    verify(mask, LAYOUT.group_ids(), valid, mode)


def test_catten_rules_hold_entry_by_entry():
    valid = _valid()
    m = np.asarray(build_mask(LAYOUT.group_ids(), valid, "catten"))
    g = LAYOUT.group_ids()
    vl = np.isin(g, [GROUP_ID[x] for x in ("bos", "visual", "proprio", "prompt")])
    act = ~vl
    for b in range(2):
        # V-L rows never see action or stop tokens.
        assert not m[b][np.ix_(vl, act)].any()
        # V-L block is causal: nothing above the diagonal.
        blk = m[b][np.ix_(vl, vl)]
        assert not np.triu(blk, 1).any()
        # ...and sees every valid earlier V-L token.
        n = vl.sum()
        assert (np.tril(np.ones((n, n), bool)) & valid[b][vl][None, :] == blk).all()
        # Action and stop rows see every valid V-L token and every action token.
        assert (m[b][np.ix_(act, vl)] == valid[b][vl][None, :]).all()
        assert m[b][np.ix_(act, act)].all()
        # Padding is never a key.
        assert not m[b][:, ~valid[b]].any()


def test_verify_rejects_action_leak_into_vl_row():
    valid = _valid()
    mask = np.array(build_mask(LAYOUT.group_ids(), valid, "catten"))
    q = LAYOUT.start("prompt") + 4
    k = LAYOUT.start("action") + 2
    mask[0, q, k] = True
    with pytest.raises(AttentionRuleViolation, match=r"query .* \(prompt\) sees key .* \(action\)"):
        verify(mask, LAYOUT.group_ids(), valid, "catten")


def test_verify_rejects_padding_key_and_broken_causality():
    valid = _valid()
    base = np.array(build_mask(LAYOUT.group_ids(), valid, "catten"))
    leak_pad = base.copy()
    leak_pad[0, LAYOUT.start("action"), LAYOUT.start("prompt")] = True  # a padded prompt slot
    with pytest.raises(AttentionRuleViolation, match="padding key"):
        verify(leak_pad, LAYOUT.group_ids(), valid, "catten")
    future = base.copy()
    future[1, LAYOUT.start("visual"), LAYOUT.start("visual") + 2] = True
    with pytest.raises(AttentionRuleViolation, match="visual -> visual: causal"):
        verify(future, LAYOUT.group_ids(), valid, "catten")


def test_gathered_sequence_keeps_the_rules():
    # A pruned layer keeps 2 of 4 visual tokens; the rule matrix of the shorter layout is the
    # full one restricted to the kept rows and columns.
    full = rule_matrix(LAYOUT.group_ids(), "catten")
    vs = LAYOUT.span("visual")
    kept = [i for i in range(LAYOUT.length) if not (vs.start <= i < vs.stop) or i in (vs.start + 1, vs.start + 3)]
    short = rule_matrix(LAYOUT.with_visual(2).group_ids(), "catten")
    assert (full[np.ix_(kept, kept)] == short).all()
