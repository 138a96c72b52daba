"""The resynchronising frame reader."""

from __future__ import annotations

import pytest

from stage import messages as m
from stage.framing import FrameParser, split_frames
from stage.messages import MsgId

STATUS = m.reply(MsgId.MOT_GET_DCSTATUSUPDATE, data=m.pack_dcstatus(m.DcStatus(1000, 0, 0x100)))
HOMED = m.reply(MsgId.MOT_MOVE_HOMED, 1)
POS = m.reply(MsgId.MOT_GET_POSCOUNTER, data=m.pack_chan_i32(-5))


def _names(frames):
    return [f.name for f in frames]


def test_split_whole_frames():
    frames, consumed, discarded = split_frames(STATUS + HOMED + POS, expect_dest=m.HOST,
                                               expect_source=m.DEVICE)
    assert _names(frames) == ["MOT_GET_DCSTATUSUPDATE", "MOT_MOVE_HOMED", "MOT_GET_POSCOUNTER"]
    assert (consumed, discarded) == (len(STATUS + HOMED + POS), 0)
    assert m.unpack_chan_i32(frames[2].data) == (1, -5)


def test_garbage_is_skipped():
    p = FrameParser()
    frames = p.feed(b"\x00\xff\x13" + STATUS + b"\x64\x04" + HOMED)
    assert _names(frames) == ["MOT_GET_DCSTATUSUPDATE", "MOT_MOVE_HOMED"]
    assert p.discarded == 5
    assert p.resyncs == 2  # two runs of garbage: 3 bytes, then 2


def test_partial_frame_waits_for_the_rest():
    p = FrameParser()
    assert p.feed(STATUS[:9]) == []
    assert p.pending == 9
    assert _names(p.feed(STATUS[9:] + POS[:3])) == ["MOT_GET_DCSTATUSUPDATE"]
    assert _names(p.feed(POS[3:])) == ["MOT_GET_POSCOUNTER"]
    assert p.discarded == 0


def test_truncated_frame_then_good_frames_resyncs():
    p = FrameParser()
    frames = p.feed(STATUS[:10] + HOMED + STATUS + POS)  # 10 bytes of a frame lost its tail
    assert _names(frames)[-2:] == ["MOT_GET_DCSTATUSUPDATE", "MOT_GET_POSCOUNTER"]
    assert p.pending == 0


def test_wrong_length_wrong_address_and_wrong_channel_are_rejected():
    p = FrameParser()
    bad_len = bytes([0x91, 0x04, 0x0D, 0x00, 0x81, 0x50]) + bytes(13)
    bad_src = bytes([0x44, 0x04, 0x01, 0x00, 0x01, 0x22])
    bad_chan = m.reply(MsgId.MOT_GET_POSCOUNTER, data=m.pack_chan_i32(7, channel=2))
    assert p.feed(bad_len + bad_src + bad_chan) == []
    assert p.discarded > 0


def test_data_messages_in_short_form_are_rejected():
    short_status = bytes([0x91, 0x04, 0x01, 0x00, 0x01, 0x50])
    assert FrameParser().feed(short_status) == []
    short_completed = bytes([0x64, 0x04, 0x01, 0x00, 0x01, 0x50])  # the document's drawing
    assert _names(FrameParser().feed(short_completed)) == ["MOT_MOVE_COMPLETED"]


def test_host_direction_parser():
    p = FrameParser(expect_dest=m.DEVICE)
    frames = p.feed(m.command(MsgId.MOT_MOVE_ABSOLUTE, data=m.pack_chan_i32(99)) + STATUS)
    assert _names(frames) == ["MOT_MOVE_ABSOLUTE"]  # a controller frame is not a host frame
    with pytest.raises(ValueError, match="expect_dest"):
        FrameParser(expect_dest=0x22)
