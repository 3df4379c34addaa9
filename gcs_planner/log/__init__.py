"""The recording: what is recorded (``topics``), the MCAP writer (``writer``) and reader
(``reader``, with recovery of truncated files), the run configuration it carries
(``run_config``) and the flight loader every tool reads through (``flight``)."""
