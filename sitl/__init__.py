"""The built-in fixed-wing SITL: dynamics, world, sensors, camera and MAVLink vehicle.

May import the companion's pure core (messages, config, guidance); never the reverse.
"""
