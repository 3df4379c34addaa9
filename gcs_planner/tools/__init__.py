"""Tools on recordings: Rerun and MAVLink replay (``replay``), tlog and CSV export
(``export``), the paper's figures and tables (``report``)."""
