# A steerlab lab spread over several machines. One machine (the lab server) runs the zenoh
# router and the backend; the simulator PC with the steering wheel runs the rig. The router
# (`steerlab router`) requires TLS with a certificate of the lab's own CA and a password per
# role, and lets each role publish only its own keys; it makes all of these on its first
# start in the zenoh-credentials volume and prints how to copy the rig PC's share. To move
# the rig to the simulator PC, copy those folders into its zenoh-credentials volume and run
# only that service there, with ZENOH_ROUTER pointing at the lab server (and the router's
# certificate naming that address: ZENOH_ROUTER_HOST=192.168.1.10 on the lab server):
#   ZENOH_ROUTER=tls/192.168.1.10:7447 docker compose up rig
# See README.md, "A lab of several machines".
name: steerlab

x-zenoh-client: &zenoh-client
  STEERLAB_ZENOH__MODE: client
  STEERLAB_ZENOH__CONNECT: '["${ZENOH_ROUTER:-tls/zenoh-router:7447}"]'
  STEERLAB_ZENOH__CREDENTIALS_DIR: /credentials
  STEERLAB_RIG: ${STEERLAB_RIG:-rig1}

services:
  zenoh-router:
    build: .
    image: steerlab:latest
    command: ["router", "--listen", "tls/0.0.0.0:7447", "--tls-name", "zenoh-router", "--tls-name", "${ZENOH_ROUTER_HOST:-localhost}"]
    restart: unless-stopped
    environment:
      STEERLAB_ZENOH__CREDENTIALS_DIR: /credentials
    ports:
      - "7447:7447"
    volumes:
      - zenoh-credentials:/credentials
    healthcheck:
      test: ["CMD-SHELL", "cat /proc/net/tcp /proc/net/tcp6 | grep -qi ':1D17 '"]
      interval: 10s
      timeout: 3s
      retries: 5

  backend:
    build: .
    image: steerlab:latest
    # The experiment server and the 3D view, supervised (restarted if one crashes).
    command: ["run", "--services", "backend,viewer", "--host", "0.0.0.0", "--port", "8000", "--no-demo"]
    restart: unless-stopped
    depends_on:
      zenoh-router:
        condition: service_healthy
    environment:
      <<: *zenoh-client
      STEERLAB_DATA_DIR: /data
      STEERLAB_ADMIN_PASSWORD: ${STEERLAB_ADMIN_PASSWORD:?set STEERLAB_ADMIN_PASSWORD for the first experimenter}
      STEERLAB_DATABASE_URL: ${STEERLAB_DATABASE_URL:-}
      STEERLAB_VIEWER__HOST: 0.0.0.0
    ports:
      - "8000:8000"
      - "8080:8080"
    volumes:
      - steerlab-data:/data
      - zenoh-credentials:/credentials:ro
    healthcheck:
      # served beyond loopback, so HTTPS with the lab certificate (liveness only, inside the container)
      test: ["CMD", "python", "-c", "import ssl, urllib.request; urllib.request.urlopen('https://127.0.0.1:8000/api/health', timeout=3, context=ssl._create_unverified_context())"]
      interval: 10s
      timeout: 5s
      retries: 5

  rig:
    image: steerlab:latest
    build: .
    # The sim node and the controller node, supervised together. With a real wheel use
    # --motor evdev and pass the device through (see `devices` below).
    command: ["run", "--services", "sim,controller", "--motor", "${STEERLAB_MOTOR:-sim}"]
    restart: unless-stopped
    depends_on:
      zenoh-router:
        condition: service_healthy
    environment:
      <<: *zenoh-client
      STEERLAB_DATA_DIR: /data
    volumes:
      - rig-logs:/data
      - zenoh-credentials:/credentials:ro
    # devices:
    #   - /dev/input/event5:/dev/input/event5   # the force-feedback wheel (evdev)
    healthcheck:
      test: ["CMD", "steerlab", "rig-health", "--timeout", "3"]
      interval: 15s
      timeout: 10s
      retries: 3

volumes:
  steerlab-data:
  rig-logs:
  zenoh-credentials:
