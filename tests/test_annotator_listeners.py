"""The annotator models' listeners: every listener hears every change, in order, and a broken one stops none."""

from __future__ import annotations

from annotator.listeners import Listeners


def test_listeners_hear_every_change_in_order_and_survive_a_broken_one(capsys):
    heard: list[tuple[str, str]] = []
    ls = Listeners()
    ls.subscribe(lambda w: heard.append(("a", w)))

    def broken(w):
        raise RuntimeError("view gone")

    ls.subscribe(broken)
    ls.subscribe(lambda w: heard.append(("c", w)))
    ls("edit")
    ls("job")
    assert heard == [("a", "edit"), ("c", "edit"), ("a", "job"), ("c", "job")]
    assert len(ls) == 3
    assert capsys.readouterr().err.count("RuntimeError: view gone") == 2


def test_a_listener_subscribed_during_a_call_hears_only_later_changes():
    heard: list[str] = []
    ls = Listeners()

    def first(w):
        if w == "edit":
            ls.subscribe(lambda v: heard.append(v))

    ls.subscribe(first)
    ls("edit")
    assert heard == []
    ls("job")
    assert heard == ["job"]
