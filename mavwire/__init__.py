"""What the wire itself defines, for both sides: MAVLink framing of the per-step messages
(:mod:`mavwire.codec`), PX4's mode numbers and names, component ids and ports
(:mod:`mavwire.px4`), MAVLink 2 signing's clock and acceptance rule (:mod:`mavwire.signing`),
and the lockstep polling loop (:mod:`mavwire.spin`); beside it, what both ends' programs read
alike: the signing key file (:mod:`mavwire.keyfile`) and the command lines' number types
(:mod:`mavwire.argtypes`)."""
