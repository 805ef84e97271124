"""The shared physical layer (docs/design.md §2): the plant (1)-(4), the scenario's reference (64), disturbance (65) and
initial state, and the frames between the paper and MAVLink. The offline loop, the service and simbridge import it;
it imports nothing of the project but ``offboard.config`` and ``offboard.jit``.
"""
