"""Controller side: slung-load model, DEA toolbox, code generation, controllers, MAVLink client."""
