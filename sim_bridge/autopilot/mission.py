"""The MAVLink mission protocol as PX4 serves it: upload, download and clearing of the mission, the
geofence and the rally points, and setting the current mission item.

Upload: MISSION_COUNT → the vehicle asks for each item with MISSION_REQUEST_INT, in order, and
ends with MISSION_ACK (ACCEPTED, or the reason it refused); a count of 0 clears. Download:
MISSION_REQUEST_LIST → MISSION_COUNT, then MISSION_REQUEST_INT (or the float MISSION_REQUEST) →
MISSION_ITEM_INT (MISSION_ITEM). MISSION_CLEAR_ALL clears one type (or all: type 255) with a
MISSION_ACK; MISSION_SET_CURRENT moves the current item and is answered with MISSION_CURRENT.
Every reply goes to the sender's system and component. A new upload of a type restarts one in
progress; an item out of order is answered by asking again for the one expected, and the last
item of a finished upload, sent again because its ACK was lost, by the ACK again, as PX4 does.
The items are kept as received (frame, command, parameters, integer latitude and longitude)
and given back the same; nothing is checked but the frame (global, relative or mission frames).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from sim_bridge.link import mavlink

C = mavlink
MISSION, FENCE, RALLY = (C.MAV_MISSION_TYPE_MISSION, C.MAV_MISSION_TYPE_FENCE,
                         C.MAV_MISSION_TYPE_RALLY)
MISSION_TYPES = (MISSION, FENCE, RALLY)
ALL_TYPES = C.MAV_MISSION_TYPE_ALL
MAX_ITEMS = 2000  # per type; a larger count is refused with NO_SPACE
#: frames of the items taken (PX4's mission feasibility takes these)
FRAMES = (C.MAV_FRAME_GLOBAL, C.MAV_FRAME_GLOBAL_INT, C.MAV_FRAME_GLOBAL_RELATIVE_ALT,
          C.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, C.MAV_FRAME_MISSION)
_INT_FRAMES = {C.MAV_FRAME_GLOBAL: C.MAV_FRAME_GLOBAL_INT,
               C.MAV_FRAME_GLOBAL_RELATIVE_ALT: C.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT}


@dataclass(frozen=True)
class Item:
    """One mission, fence or rally item as MISSION_ITEM_INT carries it.

    Parameters
    ----------
    frame, command : int
        MAV_FRAME (global frames in their ``_INT`` form) and MAV_CMD.
    autocontinue : int
        1: go on to the next item when this one is done.
    params : tuple of float, shape (4,)
        param1..param4.
    x, y : int
        Latitude and longitude, degE7 (MAV_FRAME_MISSION: the raw values).
    z : float
        Altitude, m (AMSL or above home, as the frame says).
    """

    frame: int
    command: int
    autocontinue: int
    params: tuple[float, float, float, float]
    x: int
    y: int
    z: float

    @classmethod
    def from_message(cls, msg: mavlink.MAVLink_message) -> Item:
        """The item of a MISSION_ITEM_INT, or of a MISSION_ITEM (latitude and longitude in
        degrees become degE7).

        Parameters
        ----------
        msg : MAVLink_message
            MISSION_ITEM_INT (``x``, ``y`` in degE7) or MISSION_ITEM (``x``, ``y`` in degrees;
            raw in MAV_FRAME_MISSION); ``z`` in m.

        Returns
        -------
        Item
            The item, its global frame in the ``_INT`` form.
        """
        frame = msg.frame
        if msg.get_type() == "MISSION_ITEM":
            frame = _INT_FRAMES.get(frame, frame)
            x, y = (round(v * 1e7) if frame != C.MAV_FRAME_MISSION else int(v)
                    for v in (msg.x, msg.y))
        else:
            frame = _INT_FRAMES.get(frame, frame)
            x, y = msg.x, msg.y
        return cls(frame, msg.command, msg.autocontinue,
                   (msg.param1, msg.param2, msg.param3, msg.param4), x, y, msg.z)

    def message(self, target: tuple[int, int], seq: int, current: bool, mission_type: int,
                as_int: bool = True) -> mavlink.MAVLink_message:
        """The item as MISSION_ITEM_INT (``as_int``) or MISSION_ITEM, addressed to ``target``.

        Parameters
        ----------
        target : tuple of (int, int)
            Target system and component.
        seq : int
            The item's sequence number.
        current : bool
            The item is the current mission item.
        mission_type : int
            MAV_MISSION_TYPE.
        as_int : bool
            True: MISSION_ITEM_INT (latitude, longitude in degE7); False: MISSION_ITEM (in
            degrees, the frame in its non-``_INT`` form).

        Returns
        -------
        MAVLink_message
            MISSION_ITEM_INT or MISSION_ITEM; altitude ``z`` in m.
        """
        if as_int:
            return C.MAVLink_mission_item_int_message(
                *target, seq, self.frame, self.command, int(current), self.autocontinue,
                *self.params, self.x, self.y, self.z, mission_type)
        scale = 1.0 if self.frame == C.MAV_FRAME_MISSION else 1e-7
        frame = {v: k for k, v in _INT_FRAMES.items()}.get(self.frame, self.frame)
        return C.MAVLink_mission_item_message(
            *target, seq, frame, self.command, int(current), self.autocontinue, *self.params,
            self.x * scale, self.y * scale, self.z, mission_type)


@dataclass
class _Upload:
    mission_type: int
    count: int
    partner: tuple[int, int]
    items: list[Item] = field(default_factory=list)


class MissionStore:
    """The vehicle's mission, geofence and rally points, and the transfers that change them.

    Attributes
    ----------
    items : dict[int, list of Item]
        Per MAV_MISSION_TYPE, the items in order.
    current : int
        The current mission item (MISSION_CURRENT ``seq``).
    version : int
        Grows with every change of the mission (not the fence or rally points).
    """

    def __init__(self) -> None:
        self.items: dict[int, list[Item]] = {t: [] for t in MISSION_TYPES}
        self.current = 0
        self.version = 0
        self._upload: _Upload | None = None
        self._done: dict[int, tuple[int, tuple[int, int]]] = {}  # type -> (count, partner)

    @property
    def mission(self) -> list[Item]:
        """The mission's items."""
        return self.items[MISSION]

    def handle(self, msg: mavlink.MAVLink_message) -> list[mavlink.MAVLink_message]:
        """Act on one mission-protocol message.

        Parameters
        ----------
        msg : MAVLink_message
            MISSION_COUNT, MISSION_ITEM_INT, MISSION_ITEM, MISSION_REQUEST_LIST,
            MISSION_REQUEST_INT, MISSION_REQUEST, MISSION_CLEAR_ALL, MISSION_SET_CURRENT or
            MISSION_ACK.

        Returns
        -------
        list of MAVLink_message
            The replies, addressed to the sender.
        """
        kind = msg.get_type()
        partner = (msg.get_srcSystem(), msg.get_srcComponent())
        mission_type = getattr(msg, "mission_type", MISSION)
        if kind == "MISSION_SET_CURRENT":
            return self._set_current(msg.seq)
        if kind == "MISSION_ACK":
            return []  # the end of a download
        if mission_type not in MISSION_TYPES and not (
                kind == "MISSION_CLEAR_ALL" and mission_type == ALL_TYPES):
            return [_ack(partner, C.MAV_MISSION_UNSUPPORTED, mission_type)]
        if kind == "MISSION_COUNT":
            return self._count(partner, msg.count, mission_type)
        if kind in ("MISSION_ITEM_INT", "MISSION_ITEM"):
            return self._item(partner, msg, mission_type)
        if kind == "MISSION_REQUEST_LIST":
            return [C.MAVLink_mission_count_message(*partner, len(self.items[mission_type]),
                                                    mission_type)]
        if kind in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
            items = self.items[mission_type]
            if not 0 <= msg.seq < len(items):
                return [_ack(partner, C.MAV_MISSION_INVALID_SEQUENCE, mission_type)]
            current = mission_type == MISSION and msg.seq == self.current
            return [items[msg.seq].message(partner, msg.seq, current, mission_type,
                                           as_int=kind == "MISSION_REQUEST_INT")]
        if kind == "MISSION_CLEAR_ALL":
            for t in MISSION_TYPES if mission_type == ALL_TYPES else (mission_type,):
                self._commit(t, [])
            return [_ack(partner, C.MAV_MISSION_ACCEPTED, mission_type)]
        return []

    def _count(self, partner: tuple[int, int], count: int,
               mission_type: int) -> list[mavlink.MAVLink_message]:
        if count > MAX_ITEMS:
            return [_ack(partner, C.MAV_MISSION_NO_SPACE, mission_type)]
        if count == 0:
            self._upload = None
            self._commit(mission_type, [])
            self._done[mission_type] = (0, partner)
            return [_ack(partner, C.MAV_MISSION_ACCEPTED, mission_type)]
        self._upload = _Upload(mission_type, count, partner)
        return [C.MAVLink_mission_request_int_message(*partner, 0, mission_type)]

    def _item(self, partner: tuple[int, int], msg: mavlink.MAVLink_message,
              mission_type: int) -> list[mavlink.MAVLink_message]:
        up = self._upload
        if up is None or up.mission_type != mission_type or up.partner != partner:
            done = self._done.get(mission_type)
            if done is not None and done == (msg.seq + 1, partner):  # its ACK was lost
                return [_ack(partner, C.MAV_MISSION_ACCEPTED, mission_type)]
            return []
        expected = len(up.items)
        if msg.seq != expected:
            return [C.MAVLink_mission_request_int_message(*partner, expected, mission_type)]
        if msg.frame not in FRAMES:
            self._upload = None
            return [_ack(partner, C.MAV_MISSION_UNSUPPORTED_FRAME, mission_type)]
        up.items.append(Item.from_message(msg))
        if len(up.items) < up.count:
            return [C.MAVLink_mission_request_int_message(*partner, expected + 1, mission_type)]
        self._upload = None
        self._commit(mission_type, up.items)
        self._done[mission_type] = (up.count, partner)
        return [_ack(partner, C.MAV_MISSION_ACCEPTED, mission_type)]

    def _commit(self, mission_type: int, items: list[Item]) -> None:
        self.items[mission_type] = list(items)
        if mission_type == MISSION:
            self.current = 0
            self.version += 1

    def _set_current(self, seq: int) -> list[mavlink.MAVLink_message]:
        if 0 <= seq < len(self.mission):
            self.current = seq
            self.version += 1
        return [C.MAVLink_mission_current_message(self.current, len(self.mission))]

    def set_current(self, seq: int) -> bool:
        """MAV_CMD_DO_SET_MISSION_CURRENT: move the current item.

        Parameters
        ----------
        seq : int
            The item.

        Returns
        -------
        bool
            False for an item that is not in the mission.
        """
        if not 0 <= seq < len(self.mission):
            return False
        self._set_current(seq)
        return True


def _ack(partner: tuple[int, int], result: int, mission_type: int) -> mavlink.MAVLink_message:
    return C.MAVLink_mission_ack_message(*partner, result, mission_type)
