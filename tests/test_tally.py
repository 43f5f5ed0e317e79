"""Named sums (crossloco/learn/tally.py): views of one buffer, updated by name or all at once."""

import pytest
import torch

from crossloco.learn.tally import Tally


def test_named_and_whole_updates_write_one_buffer():
    t = Tally(("a", "b"))
    t.add({"a": torch.tensor(1.0), "b": torch.tensor(2.0)})
    t["b"] += 0.5
    t.add_sums({"a": torch.tensor([1.0, 2.0]), "b": torch.tensor([3.0, 4.0])})
    assert torch.equal(t.buffer, torch.tensor([4.0, 9.5]))
    assert t.floats() == {"a": 4.0, "b": 9.5} and t.floats(t.buffer / 2) == {"a": 2.0, "b": 4.75}
    t["a"] = torch.tensor(7.0)
    assert "a" in t and "c" not in t and t.floats()["a"] == 7.0


def test_per_env_sums():
    t = Tally(("x", "y"), (3,))
    t["x"] += torch.tensor([1.0, 2.0, 3.0])
    assert list(t.numpy()["x"]) == [1.0, 2.0, 3.0] and list(t.numpy()["y"]) == [0.0, 0.0, 0.0]
    with pytest.raises(ValueError):
        Tally(("x", "x"))
