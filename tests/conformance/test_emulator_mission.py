"""The emulator's mission protocol and mission flight in-process (no sockets, simulated time): the
transfer's corner cases PX4 handles the same way, and a mission flown through the cascade."""

from __future__ import annotations

import math

from airframe import load_airframe
from mavwire.px4 import HOLD, MISSION
from sim_bridge.autopilot import Autopilot
from sim_bridge.snapshot import HOME_LAT_DEG, HOME_LON_DEG
from sim_bridge.streams import StreamTable

from .clients import mav

TICK = 1 / 250
C = mav
GCS = (245, 190)


class _Vehicle:
    def __init__(self) -> None:
        self.ap = Autopilot(load_airframe(), sysid=1, tick=TICK)
        self.streams = StreamTable("offboard", TICK)

    def send(self, msg) -> list:
        msg._header = mav.MAVLink_header(msg.id, srcSystem=GCS[0], srcComponent=GCS[1])
        return [m for m, _ in self.ap.handle(msg, self.streams)]

    def command(self, cmd: int, *p: float) -> int:
        p = [*p] + [0.0] * (7 - len(p))
        return self.send(C.MAVLink_command_long_message(1, 1, cmd, 0, *p))[0].result

    def fly(self, seconds: float) -> list:
        """Tick ``seconds``; the messages for every link it queued."""
        out = []
        for _ in range(round(seconds / TICK)):
            self.ap.tick()
            out += self.ap.broadcast
            self.ap.broadcast.clear()
        return out


def _item(seq: int, cmd: int, north: float, east: float, alt: float, hold: float = 0.0,
          frame: int = C.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT):
    lat = HOME_LAT_DEG + math.degrees(north / 6371000.0)
    lon = HOME_LON_DEG + math.degrees(east / (6371000.0 * math.cos(math.radians(HOME_LAT_DEG))))
    return C.MAVLink_mission_item_int_message(1, 1, seq, frame, cmd, 0, 1, hold, 0.5, 0,
                                              math.nan, round(lat * 1e7), round(lon * 1e7), alt)


def test_transfer_corner_cases() -> None:
    v = _Vehicle()
    (req,) = v.send(C.MAVLink_mission_count_message(1, 1, 2, 0))
    assert (req.get_type(), req.seq, req.target_system) == ("MISSION_REQUEST_INT", 0, GCS[0])
    (again,) = v.send(_item(1, 16, 0, 0, 3))  # out of order: ask again for the expected one
    assert (again.get_type(), again.seq) == ("MISSION_REQUEST_INT", 0)
    assert [m.seq for m in v.send(_item(0, 16, 0, 0, 3))] == [1]
    (ack,) = v.send(_item(1, 16, 5, 0, 3))
    assert (ack.get_type(), ack.type) == ("MISSION_ACK", C.MAV_MISSION_ACCEPTED)
    (ack,) = v.send(_item(1, 16, 5, 0, 3))  # the ACK was lost: the last item again
    assert ack.type == C.MAV_MISSION_ACCEPTED
    (count,) = v.send(C.MAVLink_mission_request_list_message(1, 1, 0))
    assert count.count == 2
    (item,) = v.send(C.MAVLink_mission_request_int_message(1, 1, 1, 0))
    assert (item.seq, item.frame, item.z) == (1, C.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, 3.0)
    (bad,) = v.send(C.MAVLink_mission_request_int_message(1, 1, 5, 0))
    assert bad.type == C.MAV_MISSION_INVALID_SEQUENCE
    (cur,) = v.send(C.MAVLink_mission_set_current_message(1, 1, 1))
    assert (cur.get_type(), cur.seq, cur.total) == ("MISSION_CURRENT", 1, 2)
    # a local frame ends the upload, the mission stays as it was
    v.send(C.MAVLink_mission_count_message(1, 1, 1, 0))
    (ack,) = v.send(_item(0, 16, 0, 0, 3, frame=C.MAV_FRAME_LOCAL_NED))
    assert ack.type == C.MAV_MISSION_UNSUPPORTED_FRAME
    assert len(v.ap.missions.mission) == 2
    # fence and rally points are their own lists; clear all empties every one
    v.send(C.MAVLink_mission_count_message(1, 1, 1, C.MAV_MISSION_TYPE_RALLY))
    rally = C.MAVLink_mission_item_int_message(1, 1, 0, 6, C.MAV_CMD_NAV_RALLY_POINT, 0, 1, 0, 0,
                                               0, 0, 0, 0, 10, C.MAV_MISSION_TYPE_RALLY)
    (ack,) = v.send(rally)
    assert ack.type == C.MAV_MISSION_ACCEPTED and len(v.ap.missions.items[2]) == 1
    (ack,) = v.send(C.MAVLink_mission_clear_all_message(1, 1, C.MAV_MISSION_TYPE_ALL))
    assert ack.type == C.MAV_MISSION_ACCEPTED
    assert all(not items for items in v.ap.missions.items.values())
    assert v.command(C.MAV_CMD_MISSION_START) == C.MAV_RESULT_DENIED  # no mission


def test_a_mission_started_on_the_ground_is_flown_through_the_cascade() -> None:
    """Climb to the first item's altitude, two waypoints (one with a 1 s hold), a DO_CHANGE_SPEED
    passed over, MISSION_ITEM_REACHED for each, then Hold at the last."""
    v = _Vehicle()
    items = [_item(0, C.MAV_CMD_NAV_WAYPOINT, 4, 0, 3, hold=1.0),
             C.MAVLink_mission_item_int_message(1, 1, 1, C.MAV_FRAME_MISSION,
                                                C.MAV_CMD_DO_CHANGE_SPEED, 0, 1, 1, 2.0, -1, 0,
                                                0, 0, math.nan),
             _item(2, C.MAV_CMD_NAV_WAYPOINT, 4, 4, 3)]
    v.send(C.MAVLink_mission_count_message(1, 1, len(items), 0))
    for m in items:
        v.send(m)
    assert v.ap.set_mode(*MISSION) == C.MAV_RESULT_ACCEPTED  # disarmed: taken
    assert v.command(C.MAV_CMD_COMPONENT_ARM_DISARM, 1) == C.MAV_RESULT_ACCEPTED
    sent = v.fly(25.0)
    reached = [m.seq for m in sent if m.get_type() == "MISSION_ITEM_REACHED"]
    assert reached == [0, 2]
    assert v.ap.mode == HOLD and v.ap.mission_status()[2] == C.MISSION_STATE_COMPLETE
    n, e, d = (float(x) for x in v.ap.plant.vehicle_position())
    assert math.hypot(n - 4, e - 4) < 0.5 and abs(-d - 3.1) < 0.5  # home is 0.1 m up
    assert any("Mission finished" in t for _, t in v.ap.statustext)
