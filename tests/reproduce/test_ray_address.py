"""``igrl reproduce --executor ray --address HOST:PORT`` where no Ray cluster answers: one line, soon, nothing left.

Ray's own ``ray.init`` retries "Failed to connect to GCS" for ever; the executor first checks that
something listens there (a TCP connection with a timeout), then gives ``ray.init`` the time of
``--connect-timeout``. Neither case starts a Ray instance: no group of their own is needed.
"""
import socket
import time

import pytest

from tests.cli_helpers import assert_one_line_error, igrl

pytest.importorskip("ray")

REPRODUCE = ["reproduce", "fake-carla", "--preset", "tiny", "--seeds", "1", "--executor", "ray"]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_nothing_listening_at_the_address_is_one_line_and_leaves_nothing(tmp_path):
    port = free_port()
    start = time.monotonic()
    proc = igrl(*REPRODUCE, "--address", f"127.0.0.1:{port}", "--out", tmp_path / "results", timeout=120)
    assert_one_line_error(proc, f"--address 127.0.0.1:{port}: no Ray cluster answers there (connection refused)",
                          "ray status", "leave --address out")
    assert time.monotonic() - start < 60
    assert not (tmp_path / "results").exists()


def test_an_address_that_is_no_ray_cluster_times_out_in_one_line(tmp_path):
    with socket.socket() as server:  # listens, and never says a word: a port of something else
        server.bind(("127.0.0.1", 0))
        server.listen(8)
        address = f"127.0.0.1:{server.getsockname()[1]}"
        proc = igrl(*REPRODUCE, "--address", address, "--connect-timeout", 5, "--out", tmp_path / "results", timeout=120)
    assert_one_line_error(proc, f"--address {address}: no Ray cluster answered within 5 s", "ray status")
    assert not (tmp_path / "results").exists()


@pytest.mark.parametrize("address, needle", [("nohost-at-all.invalid:6379", "cannot resolve"),
                                             ("127.0.0.1", "HOST:PORT"), ("127.0.0.1:port", "HOST:PORT")])
def test_an_address_that_is_not_one_is_one_line(tmp_path, address, needle):
    proc = igrl(*REPRODUCE, "--address", address, "--out", tmp_path / "results", timeout=120)
    assert_one_line_error(proc, f"--address {address}", needle)
    assert not (tmp_path / "results").exists()


def test_connect_timeout_is_for_an_address():
    assert_one_line_error(igrl(*REPRODUCE, "--connect-timeout", 5, "--out", "x"), "--connect-timeout is for --address")


def test_a_grpc_server_such_as_rays_gcs_passes_the_check():
    # Ray's GCS is a gRPC server: it answers HTTP/2's client preface with a SETTINGS frame
    from concurrent.futures import ThreadPoolExecutor

    grpc = pytest.importorskip("grpc")
    from igrl_edu.reproduce.executors.ray import check_listening

    server = grpc.server(ThreadPoolExecutor(1))
    port = server.add_insecure_port("127.0.0.1:0")
    server.start()
    try:
        check_listening(f"127.0.0.1:{port}", timeout=10)  # no ExecutorUnavailable
    finally:
        server.stop(0)
