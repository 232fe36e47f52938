"""What the wire itself defines, for both sides: MAVLink framing of the per-step messages
(:mod:`mavwire.codec`), PX4's mode numbers and names, component ids and ports
(:mod:`mavwire.px4`), and the lockstep polling loop (:mod:`mavwire.spin`)."""
