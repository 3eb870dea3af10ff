"""Where the runs find a SocketCAN bus: native vcan, or the User-mode Linux guest that has one
(guest; `pm3r-hil vm`)."""
