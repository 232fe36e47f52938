"""Who the emulator says it is: AUTOPILOT_VERSION and PROTOCOL_VERSION.

The HEARTBEAT names MAV_AUTOPILOT_PX4 because the emulator speaks PX4's dialect of MAVLink
(custom modes, command and parameter semantics, as ``docs/sim.md`` lists them); it is not PX4 and
has only the parts of PX4's behaviour it emulates. So AUTOPILOT_VERSION claims no PX4 release:
``flight_sw_version`` (and the middleware, OS and board versions) is 0, no version, and the vendor
and product ids are 0. Its capabilities are those the emulator has.
"""

from __future__ import annotations

import struct

from sim_bridge.link import mavlink

MAVLINK_MSG_ID_PROTOCOL_VERSION = 300

# what the emulator does: MAVLink 2, COMMAND_INT, the mission protocol with MISSION_ITEM_INT
# (mission, geofence and rally points), local-NED and attitude offboard setpoints, flight
# termination, byte-wise INT32 parameters
CAPABILITIES = (mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
                | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_INT
                | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE
                | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY
                | mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
                | mavlink.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
                | mavlink.MAV_PROTOCOL_CAPABILITY_FLIGHT_TERMINATION
                | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE)
FLIGHT_SW_VERSION = 0  # no PX4 release is claimed


def autopilot_version(sysid: int) -> mavlink.MAVLink_message:
    """AUTOPILOT_VERSION of the emulator (see the module docstring).

    Parameters
    ----------
    sysid : int
        MAVLink system id; the ``uid`` is 1000 + ``sysid``.

    Returns
    -------
    MAVLink_message
        :data:`CAPABILITIES`, software versions 0, no custom version hashes, no vendor or
        product id.
    """
    return mavlink.MAVLink_autopilot_version_message(
        CAPABILITIES, FLIGHT_SW_VERSION, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, 1000 + sysid)


class ProtocolVersionMessage(mavlink.MAVLink_message):
    """PROTOCOL_VERSION (300), which pymavlink's common dialect lacks: sent only, as PX4's
    ``send_protocol_version`` fills it (version 200 on a MAVLink 2 link, 100..200, no hashes).

    Parameters
    ----------
    version, min_version, max_version : int
        MAVLink protocol versions times 100.
    """

    id = MAVLINK_MSG_ID_PROTOCOL_VERSION
    msgname = "PROTOCOL_VERSION"
    fieldnames = ["version", "min_version", "max_version", "spec_version_hash",
                  "library_version_hash"]
    crc_extra = 217
    unpacker = struct.Struct("<HHH8B8B")

    def __init__(self, version: int = 200, min_version: int = 100,
                 max_version: int = 200) -> None:
        super().__init__(self.id, self.msgname)
        self._fieldnames = self.fieldnames
        self.version, self.min_version, self.max_version = version, min_version, max_version
        self.spec_version_hash = self.library_version_hash = bytes(8)

    def pack(self, mav: mavlink.MAVLink, force_mavlink1: bool = False) -> bytes:
        """The MAVLink 2 frame.

        Parameters
        ----------
        mav : MAVLink
            The link's encoder (sequence number, system and component id, signing).
        force_mavlink1 : bool
            Passed on to pymavlink's framing.

        Returns
        -------
        bytes
            The frame.
        """
        payload = self.unpacker.pack(self.version, self.min_version, self.max_version,
                                     *self.spec_version_hash, *self.library_version_hash)
        return self._pack(mav, self.crc_extra, payload, force_mavlink1=force_mavlink1)
