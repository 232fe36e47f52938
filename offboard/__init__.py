"""The controller side (companion computer): the DEA toolbox (`dea`), the slung-load controllers
and trajectories (`control`), the MAVLink flight client (`flight`), learning (`learning`), `sls`."""
