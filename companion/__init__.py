"""The companion-computer application: bearing-only reactive guidance over MAVLink.

Never imports ``sitl``: everything here must fly on a real aircraft.
"""
