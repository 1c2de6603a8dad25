"""Stage 3: CAtten, the V-L-A coupled attention mask.

Attention is declared per token group, as rules from a query group to a key group, and a mask
is built from those rules and checked against them by ``verify`` (the role Octo's
``verify_causality`` plays there). The LLM sequence is

    [BOS, visual (N_v), proprio, prompt (left-padded bucket), K*D action tokens, stop]

CAtten's rules:
  * causal over the vision-language groups [BOS, visual, proprio, prompt];
  * action and stop tokens see every V-L token and each other (bidirectional);
  * V-L tokens never see action or stop tokens.
Padding is never a key. The "causal" and "bidirectional" ablations are other rule tables over
the same groups.
"""

from __future__ import annotations

from dataclasses import dataclass

import jax.numpy as jnp
import numpy as np

# Token groups, in sequence order. Their ids index the rule tables.
GROUPS = ("bos", "visual", "proprio", "prompt", "action", "stop")
GROUP_ID = {g: i for i, g in enumerate(GROUPS)}
VL_GROUPS = ("bos", "visual", "proprio", "prompt")
ACTION_GROUPS = ("action", "stop")

# Rules: what a query of one group may see of a key of another.
NONE, CAUSAL, ALL = 0, 1, 2
RULE_NAMES = {NONE: "none", CAUSAL: "causal", ALL: "all"}


def _table(rule_for) -> np.ndarray:
    t = np.zeros((len(GROUPS), len(GROUPS)), np.int8)
    for q in GROUPS:
        for k in GROUPS:
            t[GROUP_ID[q], GROUP_ID[k]] = rule_for(q, k)
    return t


def _catten_rule(q: str, k: str) -> int:
    if q in VL_GROUPS:
        return CAUSAL if k in VL_GROUPS else NONE
    return ALL  # action / stop rows see all V-L tokens and all action tokens


RULES = {
    "catten": _table(_catten_rule),
    "causal": _table(lambda q, k: CAUSAL),
    "bidirectional": _table(lambda q, k: ALL),
}


def describe(mode: str) -> list[str]:
    """Human-readable rule list of one mode, e.g. ``'prompt -> action: none'``."""
    t = RULES[mode]
    return [f"{q} -> {k}: {RULE_NAMES[int(t[GROUP_ID[q], GROUP_ID[k]])]}" for q in GROUPS for k in GROUPS]


@dataclass(frozen=True)
class SeqLayout:
    """Static layout of the LLM sequence: group sizes in order (proprio may be 0)."""

    num_visual: int
    num_proprio: int
    num_prompt: int
    num_action: int

    @property
    def sizes(self) -> tuple[int, ...]:
        return (1, self.num_visual, self.num_proprio, self.num_prompt, self.num_action, 1)

    @property
    def length(self) -> int:
        return sum(self.sizes)

    def start(self, group: str) -> int:
        return sum(self.sizes[: GROUP_ID[group]])

    def span(self, group: str) -> slice:
        s = self.start(group)
        return slice(s, s + self.sizes[GROUP_ID[group]])

    def group_ids(self) -> np.ndarray:
        return np.repeat(np.arange(len(GROUPS), dtype=np.int32), self.sizes)

    def with_visual(self, n: int) -> "SeqLayout":
        return SeqLayout(n, self.num_proprio, self.num_prompt, self.num_action)


def rule_matrix(group_ids: np.ndarray, mode: str) -> np.ndarray:
    """Static (S, S) bool matrix of what each query may see, before padding is applied.

    Positions are in sequence order; a gathered (pruned) sequence keeps that order, so the same
    function serves it.
    """
    if mode not in RULES:
        raise ValueError(f"attention mode must be one of {tuple(RULES)}; got {mode!r}")
    rules = RULES[mode][group_ids[:, None], group_ids[None, :]]
    order = np.arange(len(group_ids))
    causal_ok = order[None, :] <= order[:, None]
    return (rules == ALL) | ((rules == CAUSAL) & causal_ok)


def build_mask(group_ids: np.ndarray, key_valid: jnp.ndarray, mode: str) -> jnp.ndarray:
    """(B, S, S) bool mask: the static rule matrix with padding keys removed.

    ``key_valid`` is (B, S) bool. BOS is always valid, so every row sees at least one key.
    """
    static = jnp.asarray(rule_matrix(group_ids, mode))
    return static[None, :, :] & key_valid[:, None, :]


class AttentionRuleViolation(AssertionError):
    pass


def verify(mask, group_ids, key_valid, mode: str) -> None:
    """Check a (B, S, S) mask against the rules of ``mode`` and the padding.

    Raises ``AttentionRuleViolation`` naming the first offending query/key pair: a V-L row that
    sees an action token, a causal rule broken, a padding key seen, or an allowed key missing.
    """
    mask = np.asarray(mask, bool)
    key_valid = np.asarray(key_valid, bool)
    group_ids = np.asarray(group_ids)
    if mask.ndim != 3 or mask.shape[1:] != (len(group_ids), len(group_ids)):
        raise AttentionRuleViolation(f"mask must be (B, {len(group_ids)}, {len(group_ids)}); got {mask.shape}")
    expected = rule_matrix(group_ids, mode)[None] & key_valid[:, None, :]
    bad = np.argwhere(mask != expected)
    if len(bad):
        b, q, k = (int(i) for i in bad[0])
        gq, gk = GROUPS[group_ids[q]], GROUPS[group_ids[k]]
        rule = RULE_NAMES[int(RULES[mode][group_ids[q], group_ids[k]])]
        what = "sees" if mask[b, q, k] else "does not see"
        why = "padding key" if not key_valid[b, k] else f"rule {gq} -> {gk}: {rule}"
        raise AttentionRuleViolation(
            f"{mode} mask violated at batch {b}: query {q} ({gq}) {what} key {k} ({gk}); {why}"
            f" ({len(bad)} entries differ in all)")
