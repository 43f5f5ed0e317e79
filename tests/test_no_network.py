"""The suite never leaves the machine: pytest-socket (pyproject's addopts) refuses a connection to any host but
loopback, while loopback itself, which the drive and browser tests use, stays open."""

import socket

import pytest
from pytest_socket import SocketConnectBlockedError


@pytest.mark.filterwarnings("ignore:A test tried to use socket")
@pytest.mark.parametrize("address", [("192.0.2.1", 80), ("8.8.8.8", 53)])  # TEST-NET-1 (never routed), a public DNS
def test_a_connection_off_the_machine_is_refused(address):
    with pytest.raises(SocketConnectBlockedError):
        socket.create_connection(address, timeout=1)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as udp, pytest.raises(SocketConnectBlockedError):
        udp.connect(address)


def test_loopback_stays_open():
    with socket.socket() as server:
        server.bind(("127.0.0.1", 0))
        server.listen(1)
        with socket.create_connection(server.getsockname(), timeout=5) as client:
            peer, _ = server.accept()
            client.sendall(b"ok")
            assert peer.recv(2) == b"ok"
            peer.close()
