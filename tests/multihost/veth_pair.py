"""Two Linux network namespaces joined by one veth pair: two "hosts" on one machine.

    with VethPair() as net:
        net.farm_ip, net.agents_ip           # 10.A.B.1 and 10.A.B.2 (a /30 of its own)
        net.popen("farm", [...])             # a process whose only network is that namespace's
        net.farm_name                        # a host name both namespaces resolve to farm_ip

Each namespace has its own loopback and one veth end; nothing else, so a process in one reaches
the other only at the peer's veth address (its 127.0.0.1 is its own). Names and the subnet are
unique per pair (parallel runs do not collide); the namespaces (and with them the veth pair)
are removed on leaving, after the processes started in them are killed by process group.
`ip netns exec` mounts `/etc/netns/NAME/hosts` over `/etc/hosts`: that file (made here, removed
on leaving) names the farm for processes in both namespaces, as a LAN's DNS would.
Needs root and iproute2 (`make test` installs it).
"""

from __future__ import annotations

import os
import secrets
import shutil
import signal
import subprocess
import time
from pathlib import Path

NETNS_ETC = Path("/etc/netns")
IP_TIMEOUT_S = 10.0


def available() -> str | None:
    """None when namespaces can be made here, else why not (for a skip message)."""
    if shutil.which("ip") is None:
        return "iproute2 is not installed (make test installs it)"
    if os.geteuid() != 0:
        return "network namespaces need root"
    return None


def _ip(*args: str) -> None:
    result = subprocess.run(["ip", *args], capture_output=True, text=True, timeout=IP_TIMEOUT_S)
    if result.returncode != 0:
        raise RuntimeError(f"ip {' '.join(args)}: {result.stderr.strip()}")


class VethPair:
    def __init__(self) -> None:
        tag = secrets.token_hex(3)
        self.names = {"farm": f"mg-{tag}-farm", "agents": f"mg-{tag}-agents"}
        self.links = {"farm": f"mgf{tag}", "agents": f"mga{tag}"}  # 15 characters at most
        a, b = secrets.randbelow(200) + 20, secrets.randbelow(64) * 4
        self.farm_ip, self.agents_ip = f"10.{a}.{b}.1", f"10.{a}.{b}.2"
        self.farm_name = f"farm-{tag}.test"  # RFC 2606: never a real name
        self.processes: list[subprocess.Popen] = []

    def __enter__(self) -> VethPair:
        try:
            for ns in self.names.values():
                _ip("netns", "add", ns)
            _ip("link", "add", self.links["farm"], "netns", self.names["farm"], "type", "veth",
                "peer", "name", self.links["agents"], "netns", self.names["agents"])
            for side, address in (("farm", self.farm_ip), ("agents", self.agents_ip)):
                ns, link = self.names[side], self.links[side]
                _ip("-n", ns, "addr", "add", f"{address}/30", "dev", link)
                _ip("-n", ns, "link", "set", link, "up")
                _ip("-n", ns, "link", "set", "lo", "up")
                hosts = NETNS_ETC / ns / "hosts"
                hosts.parent.mkdir(parents=True, exist_ok=True)
                hosts.write_text(f"127.0.0.1 localhost\n{self.farm_ip} {self.farm_name}\n")
        except BaseException:
            self.__exit__(None, None, None)
            raise
        return self

    def command(self, side: str, argv: list[str]) -> list[str]:
        return ["ip", "netns", "exec", self.names[side], *argv]

    def popen(self, side: str, argv: list[str], **kwargs) -> subprocess.Popen:
        """`argv` in namespace `side`, in a session of its own (killed by group on leaving)."""
        process = subprocess.Popen(self.command(side, argv), start_new_session=True, **kwargs)
        self.processes.append(process)
        return process

    def run(self, side: str, argv: list[str], *, timeout: float, **kwargs):
        """`argv` in namespace `side` to its end (killed by group at `timeout`)."""
        process = self.popen(side, argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                             text=True, **kwargs)
        try:
            out, err = process.communicate(timeout=timeout)
        except subprocess.TimeoutExpired:
            stop(process, grace=0)
            out, err = process.communicate()
            raise AssertionError(f"{argv[:3]} ran past {timeout:g} s:\n{out}\n{err}") from None
        return subprocess.CompletedProcess(process.args, process.returncode, out, err)

    def __exit__(self, *exc) -> None:
        stop(*reversed(self.processes))
        for ns in self.names.values():
            # Whatever still runs there was started by this test (a server's own session, say)
            listed = subprocess.run(["ip", "netns", "pids", ns], capture_output=True, text=True,
                                    timeout=IP_TIMEOUT_S)
            for pid in listed.stdout.split():
                try:
                    os.kill(int(pid), signal.SIGKILL)
                except ProcessLookupError:
                    pass
            # a namespace's veth end goes with it, and its peer
            subprocess.run(["ip", "netns", "delete", ns], capture_output=True,
                           timeout=IP_TIMEOUT_S)
            shutil.rmtree(NETNS_ETC / ns, ignore_errors=True)


def stop(*processes: subprocess.Popen, grace: float = 10.0) -> None:
    """SIGTERM to each process's group at once, SIGKILL to what is left after `grace` seconds."""
    running = [p for p in processes if p.poll() is None]
    for process in running:
        _signal_group(process, signal.SIGTERM)
    deadline = time.monotonic() + grace
    for process in running:
        try:
            process.wait(timeout=max(0.0, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            pass
        _signal_group(process, signal.SIGKILL)
        process.wait(timeout=5)


def _signal_group(process: subprocess.Popen, sig: int) -> None:
    try:
        os.killpg(process.pid, sig)
    except ProcessLookupError:
        pass
