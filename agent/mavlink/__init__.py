"""The MAVLink edge: framing, transports, signing, the vehicle link and the arm sequence."""
