# The offboard service and the built-in vehicle; the same commands as the README.
#   docker build -t ssnn-appc .
#   docker run --rm ssnn-appc                      # make demo: the paper scenario over MAVLink, lockstep
#   docker run --rm --network host ssnn-appc python -m offboard --udp 14540 --output attitude   # a PX4 SITL
# Loopback only by default: with --network host the service listens on the host's 127.0.0.1.
FROM python:3.11-slim
WORKDIR /app
COPY pyproject.toml README.md ./
COPY offboard ./offboard
COPY simbridge ./simbridge
COPY configs ./configs
COPY bench ./bench
COPY tests ./tests
COPY Makefile ./
RUN pip install --no-cache-dir -e '.[test]' && python -c "import offboard.sim, simbridge"
# compile every kernel into the image (controllers and plant), so no container pays for it at its first flight
RUN python -m offboard compare --duration 0.05 --quiet --out /tmp/warm-up && rm -rf /tmp/warm-up
CMD ["sh", "-c", "python -m offboard --sim --lockstep --output torque --out runs/demo && python -m offboard report runs/demo"]
