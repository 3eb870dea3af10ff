"""The drives' CAN FD bus as the host sees it: the protocol (firmware/protocol/pm3r.dbc through
cantools, typed) and CAN logs in candump's format."""
