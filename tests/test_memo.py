"""The bounded process-local memo behind the plan, path and bound memos."""

from __future__ import annotations

import pytest

from channel.common.memo import BoundedMemo


def test_the_oldest_entry_leaves_first_and_a_kept_key_is_replaced_in_place() -> None:
    memo: BoundedMemo[str, int] = BoundedMemo(2)
    memo.put("a", 1)
    memo.put("b", 2)
    memo.put("a", 10)  # already kept: replaced, nothing dropped
    assert (memo.get("a"), memo.get("b"), len(memo)) == (10, 2, 2)
    memo.put("c", 3)  # full: "a", put first, leaves
    assert (memo.get("a"), memo.get("b"), memo.get("c"), len(memo)) == (None, 2, 3, 2)
    memo.clear()
    assert len(memo) == 0 and memo.get("b") is None


def test_a_memo_must_hold_something() -> None:
    with pytest.raises(ValueError, match="at least one entry"):
        BoundedMemo(0)
