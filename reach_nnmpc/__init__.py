"""reach_nnmpc."""

import serial as _serial

# The replay:// pyserial URL handler (reach_nnmpc/replay/protocol_replay.py) is registered the way pyserial expects:
# serial.serial_for_url("replay://...") imports "<package>.protocol_replay" for each package named in
# serial.protocol_handler_packages. Naming the package here, at the package root, makes replay:// work for every
# user of the project (driver_node's `port`, `arm --port`, `collect --port`, a script with a SerialLink) without
# any of them importing the replay code, and without the driver naming it: driver/link.py opens every URL through
# serial_for_url and knows nothing above it. Only a string is added; pyserial imports the handler on first use.
if "reach_nnmpc.replay" not in _serial.protocol_handler_packages:
    _serial.protocol_handler_packages.append("reach_nnmpc.replay")
