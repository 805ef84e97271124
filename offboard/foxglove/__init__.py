"""Foxglove: the live bridge from Zenoh (:mod:`.bridge`) and flight.mcap of every run (:mod:`.record`),
with the same channels (:mod:`.channels`)."""
