"""CycloneDDS endpoints that move serialized samples: one participant, raw writers and readers.

`DdsNode(interface, domain_id)` configures its domain explicitly instead of through
CYCLONEDDS_URI: on `lo` it binds the loopback interface, never multicasts and finds its peers by
unicast to 127.0.0.1 (participant indices 0..`MAX_PARTICIPANTS`-1), so nothing leaves the
machine; on any other interface (the G1's network, usually 192.168.123.x) it binds that
interface with CycloneDDS's default discovery, as Unitree's SDK does. The G1 and
unitree_mujoco use domain 0 and 1.

Samples are written and taken as the bytes `bwm.deploy.dds.codec` builds and parses: the
topic keeps its IDL class (type name and XTypes data for matching), but no Python object per
motor is ever built on the live path.
"""

from __future__ import annotations

from bwm.errors import BwmInputError

MAX_PARTICIPANTS = 16
"""Loopback participants that find each other (one bridge, one deploy, tests and tools)."""
DEFAULT_DOMAIN_ID = 0
"""The domain a G1 publishes on."""
_DOMAINS: dict[int, tuple[str, object]] = {}
"""Domain id -> (configuration, the process's Domain entity)."""


def domain_xml(interface: str) -> str:
    """The CycloneDDS configuration of a node on `interface` (module docstring)."""
    if interface in ("lo", "127.0.0.1", "localhost"):
        return (
            "<CycloneDDS><Domain Id='any'><General>"
            "<Interfaces><NetworkInterface name='lo'/></Interfaces>"
            "<AllowMulticast>false</AllowMulticast></General>"
            "<Discovery><ParticipantIndex>auto</ParticipantIndex>"
            f"<MaxAutoParticipantIndex>{MAX_PARTICIPANTS - 1}</MaxAutoParticipantIndex>"
            "<Peers><Peer address='127.0.0.1'/></Peers></Discovery>"
            "</Domain></CycloneDDS>"
        )
    return (
        "<CycloneDDS><Domain Id='any'><General>"
        f"<Interfaces><NetworkInterface name='{interface}'/></Interfaces>"
        "</General></Domain></CycloneDDS>"
    )


class RawWriter:
    """Writes serialized samples on one topic."""

    def __init__(self, writer) -> None:
        """Wrap a CycloneDDS DataWriter."""
        from cyclonedds._clayer import ddspy_write

        self._writer, self._write = writer, ddspy_write

    def write(self, data: bytes) -> None:
        """Send one sample (bytes from `Codec.encode`)."""
        ret = self._write(self._writer._ref, data)
        if ret < 0:
            raise OSError(f"DDS write failed ({ret})")

    @property
    def matched(self) -> int:
        """Readers currently matched (0: nobody listens)."""
        return len(self._writer.get_matched_subscriptions())


class RawReader:
    """Takes serialized samples from one topic; `wait` blocks without holding the GIL."""

    def __init__(self, reader) -> None:
        """Wrap a CycloneDDS DataReader and a wait set on its new data."""
        from cyclonedds._clayer import ddspy_take
        from cyclonedds.core import InstanceState, ReadCondition, SampleState, ViewState, WaitSet

        self._reader, self._take = reader, ddspy_take
        self._mask = SampleState.Any | ViewState.Any | InstanceState.Any
        self._cond = ReadCondition(reader, SampleState.NotRead | ViewState.Any | InstanceState.Any)
        self._waitset = WaitSet(reader.participant)
        self._waitset.attach(self._cond)

    def take(self, n: int = 64) -> list[bytes]:
        """Up to `n` samples that arrived since the last call, oldest first (never blocks)."""
        return [data for data, _ in self.take_stamped(n)]

    def take_stamped(self, n: int = 64) -> list[tuple[bytes, int]]:
        """`take`, each sample with its writer's source timestamp (ns since the epoch)."""
        got = self._take(self._reader._ref, self._mask, n)
        if isinstance(got, int):
            raise OSError(f"DDS take failed ({got})")
        return [(data, info.source_timestamp) for data, info in got if info.valid_data]

    def wait(self, timeout_s: float) -> bool:
        """Block until a sample is ready or `timeout_s` passed; True if one is ready."""
        return self._waitset.wait(int(timeout_s * 1e9)) > 0


class DdsNode:
    """One DomainParticipant on an interface; makes raw writers and readers of `bwm`'s topics."""

    def __init__(self, interface: str = "lo", domain_id: int = DEFAULT_DOMAIN_ID) -> None:
        """Create the domain and participant.

        Raises:
            BwmInputError: CycloneDDS cannot use `interface`.
        """
        from cyclonedds.core import DDSException
        from cyclonedds.domain import Domain, DomainParticipant

        xml = domain_xml(interface)
        try:
            # A domain is configured once per process; later nodes on it share that.
            known = _DOMAINS.get(domain_id)
            if known is None:
                _DOMAINS[domain_id] = known = (xml, Domain(domain_id, xml))
            if known[0] != xml:
                raise BwmInputError(
                    f"--interface {interface}",
                    f"domain {domain_id} already runs on another interface in this process",
                    "use one interface per domain",
                )
            self.participant = DomainParticipant(domain_id)
        except DDSException as exc:
            raise BwmInputError(
                f"--interface {interface}",
                f"CycloneDDS cannot start on it ({exc})",
                "name the network interface the robot is on (`ip -br addr`), or lo",
            ) from None
        self.interface, self.domain_id = interface, domain_id

    def _topic(self, name: str, cls):
        from cyclonedds.topic import Topic

        return Topic(self.participant, name, cls)

    def writer(self, topic: str, cls) -> RawWriter:
        """A writer of `topic` (reliable, newest sample only: any reader QoS matches it)."""
        from cyclonedds.core import Policy, Qos
        from cyclonedds.pub import DataWriter

        qos = Qos(Policy.Reliability.Reliable(0), Policy.History.KeepLast(1))
        return RawWriter(DataWriter(self.participant, self._topic(topic, cls), qos=qos))

    def reader(self, topic: str, cls, depth: int = 8) -> RawReader:
        """A reader of `topic` (best effort) keeping the newest `depth` samples."""
        from cyclonedds.core import Policy, Qos
        from cyclonedds.sub import DataReader

        qos = Qos(Policy.Reliability.BestEffort, Policy.History.KeepLast(depth))
        return RawReader(DataReader(self.participant, self._topic(topic, cls), qos=qos))

    def close(self) -> None:
        """Delete the participant and everything it made."""
        self.participant = None
