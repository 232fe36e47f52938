"""MAVLink's log protocol over the emulator's own ULog flight logs, as PX4 1.18 answers it.

``sls sim --log-dir DIR`` writes one ULog file per armed period (``sim_bridge.flight_ulog``);
LOG_REQUEST_LIST lists them, LOG_REQUEST_DATA sends their bytes, unchanged, so a downloaded file
is the file on disk. As PX4 1.18 SITL: the ids are 0..n-1, newest first; LOG_ENTRY's
``num_logs`` and ``last_log_num`` are both the number of logs, ``time_utc`` the file's last
change (s since the epoch) and ``size`` its size now; with no log one LOG_ENTRY with ``id``,
``num_logs`` and ``size`` 0 (which MAVSDK takes as "no log files"). A data request sends
LOG_DATA of up to 90 bytes each from ``ofs`` for ``count`` bytes, the last one shorter at the
end of the file; a request at or past the end, or for an id not listed, is answered with
nothing. The bytes of one request go out at once (PX4 paces them by the link's bandwidth).
LOG_REQUEST_END ends nothing here (a transfer has no state between requests).
"""

from __future__ import annotations

from pathlib import Path

from sim_bridge.link import mavlink

DATA_LEN = 90  # LOG_DATA's payload, bytes


class LogFiles:
    """The flight logs of one emulated vehicle, served by id.

    Parameters
    ----------
    folder : Path or None
        Where the ``*.ulg`` files are (searched recursively); None: no logs.
    """

    def __init__(self, folder: Path | None = None) -> None:
        self.folder = folder
        self._listed: list[Path] = []

    def files(self) -> list[Path]:
        """The log files now, newest first (by their ``YYYY-MM-DD/HH_MM_SS`` names).

        Returns
        -------
        list of Path
            The files; empty without a folder.
        """
        if self.folder is None or not self.folder.is_dir():
            return []
        return sorted(self.folder.rglob("*.ulg"),
                      key=lambda p: p.relative_to(self.folder).as_posix(), reverse=True)

    def request_list(self, msg: mavlink.MAVLink_message) -> list[mavlink.MAVLink_message]:
        """LOG_REQUEST_LIST: a LOG_ENTRY for each listed id in ``start``..``end``.

        Parameters
        ----------
        msg : MAVLink_message
            The request.

        Returns
        -------
        list of MAVLink_message
            The LOG_ENTRY messages (one with ``num_logs`` 0 when there is no log).
        """
        self._listed = files = self.files()
        n = len(files)
        if n == 0:
            return [mavlink.MAVLink_log_entry_message(0, 0, 0, 0, 0)]
        out = []
        for i in range(max(0, msg.start), min(n - 1, msg.end) + 1):
            try:
                st = files[i].stat()
            except OSError:
                continue
            out.append(mavlink.MAVLink_log_entry_message(i, n, n, int(st.st_mtime),
                                                         min(st.st_size, 2**32 - 1)))
        return out

    def request_data(self, msg: mavlink.MAVLink_message) -> list[mavlink.MAVLink_message]:
        """LOG_REQUEST_DATA: the bytes ``ofs``..``ofs + count`` of log ``id``.

        Parameters
        ----------
        msg : MAVLink_message
            The request.

        Returns
        -------
        list of MAVLink_message
            LOG_DATA messages in order; none for an unknown id or an offset past the end.
        """
        files = self._listed or self.files()
        if not 0 <= msg.id < len(files):
            return []
        try:
            with open(files[msg.id], "rb") as f:
                f.seek(msg.ofs)
                data = f.read(msg.count)
        except OSError:
            return []
        out = []
        for k in range(0, len(data), DATA_LEN):
            chunk = data[k:k + DATA_LEN]
            out.append(mavlink.MAVLink_log_data_message(
                msg.id, msg.ofs + k, len(chunk), chunk.ljust(DATA_LEN, b"\0")))
        return out
