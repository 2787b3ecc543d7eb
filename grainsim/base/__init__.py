"""What every part of grainsim shares: errors, add-on names, warnings, threads, regions.

Below the engine, the boundaries, the sources and the sinks (which all import
it); it imports nothing of grainsim but :mod:`grainsim.contact`'s input checks.
"""
