"""The ground-station side: a synchronous MAVLink client (`client`) for the `auv` commands and
the tests. DEFAULT_URL lives here so a command's parser can show it without importing
pymavlink."""

DEFAULT_URL = "udpin:127.0.0.1:14550"
MODES = {"standby": 0, "auto": 1, "guided": 2, "loiter": 3, "surface": 4}   # HEARTBEAT.custom_mode
MODE_NAMES = {v: k for k, v in MODES.items()}
