"""The link between merrow and a vehicle: one protocol, implemented by the simulator and by autopilot adapters.

See :mod:`merrow.vehicle.interface`.
"""
