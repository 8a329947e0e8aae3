"""nica-mission: terrain-safe MAVLink missions planned with the Newtonian Imperialist Competitive Algorithm."""

__version__ = "0.1.0"
