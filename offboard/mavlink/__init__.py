"""The shared wire layer (docs/design.md §2, 6): MAVLink vocabulary and hardened signing, used by the service and simbridge.

* :mod:`.protocol` - the one dialect, PX4 and ArduCopter mode tables, type masks, magic codes, result names;
* :mod:`.signing` - key files, the signing clock, and the HMAC-first signature check both ends install.

Nothing here does I/O on a socket; the service's link and simbridge's UDP link are built on top.
"""
