"""one_batch: a page update's messages reach the pages together, without holding the sender."""

from __future__ import annotations

import threading

import pytest

from jerboa_lab.webui.server import free_port, one_batch, open_server


@pytest.fixture
def web():
    w = open_server(port=free_port())
    yield w
    w.stop()


def queued_since(buf, n0: int) -> list[str]:
    return [type(buf.message_from_id[i]).__name__ for i in range(n0, buf.message_counter)
            if i in buf.message_from_id]  # fmt: skip


def test_messages_wait_for_the_end_of_the_block_and_keep_their_order(web):
    buf = web.viser._websock_server.get_message_buffer()
    gui = web.viser.gui

    def update(tag: str) -> None:
        md = gui.add_markdown(f"{tag} start")
        md.content = f"{tag} one"
        gui.add_button(f"{tag} button")

    n0 = buf.message_counter
    update("direct")
    direct = queued_since(buf, n0)
    n1 = buf.message_counter
    with one_batch(web.viser):
        update("batched")
        assert buf.message_counter == n1  # nothing queued for sending yet ...
        assert buf.atomic_counter == 0  # ... and the sender is not held while we compute
    assert queued_since(buf, n1) == direct  # the same messages, in the same order
    assert "push" not in vars(buf)  # the buffer's own method is back
    n2 = buf.message_counter
    gui.add_markdown("after")  # after the block: straight to the buffer
    assert buf.message_counter > n2


def test_a_message_from_another_thread_joins_the_batch(web):
    buf = web.viser._websock_server.get_message_buffer()
    mine = web.viser.gui.add_markdown("mine")
    theirs = web.viser.gui.add_markdown("theirs")
    before = buf.message_counter
    with one_batch(web.viser):
        mine.content = "mine 1"
        t = threading.Thread(target=lambda: setattr(theirs, "content", "theirs 1"))
        t.start()
        t.join()
        assert buf.message_counter == before  # captured, not lost and not ahead of the batch
        mine.content = "mine 2"
    assert buf.message_counter == before + 3
    assert mine.content == "mine 2" and theirs.content == "theirs 1"


def test_an_error_in_the_block_still_sends_what_was_queued(web):
    buf = web.viser._websock_server.get_message_buffer()
    md = web.viser.gui.add_markdown("start")
    before = buf.message_counter
    with pytest.raises(RuntimeError), one_batch(web.viser):
        md.content = "queued"
        raise RuntimeError("a failed update")
    assert buf.message_counter == before + 1 and buf.atomic_counter == 0
    assert "push" not in vars(buf)
