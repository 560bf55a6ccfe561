"""Two hosts on one machine: a robot PC and a workstation joined by one network link.

:class:`TwoHosts` makes them from unprivileged namespaces (no root needed, nothing sent
outside them):

- the *robot* is a process ``unshare --user --map-root-user --net --mount sleep`` (the
  holder): a user namespace in which this user is root, with a network and a mount
  namespace of its own;
- the *workstation* is a second holder started inside the robot's user namespace
  (``nsenter --user``) as ``unshare --net --mount sleep``: another network and mount
  namespace, owned by the same user namespace, so the robot's root may move a device into
  it;
- a veth pair created in the robot's namespace, its peer moved into the workstation's
  (``ip link add ... peer name ... netns PID``); addresses from the benchmarking range
  198.18.0.0/15 (RFC 2544), a route for multicast (224.0.0.0/4) on the link, ``lo`` up.
  Each namespace has ``lo`` and its end of the pair and nothing else (checked), so no
  packet can leave them;
- each host its own ``/dev/shm`` (a tmpfs mounted in its mount namespace), and
  ``FASTDDS_BUILTIN_TRANSPORTS=UDPv4``: Fast DDS uses shared memory between the processes of
  one machine whatever their network namespace, and two hosts share no memory.

Node processes start inside a host with ``nsenter --target HOLDER --user
--preserve-credentials --net --mount`` (no fork: the process started is the node, the
leader of its own process group, killed by the kernel if the test process dies), through
:class:`ros_harness.Processes`: the same captured output, the same SIGINT, SIGTERM,
SIGKILL teardown and the same problems (died, unclean stop, traceback) as
:class:`ros_harness.RosGraph`.  The domain id is leased likewise.  Discovery is
``ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET``, multicast over the link.

``TwoHosts(user_namespace=False)``, for root only, makes the same hosts without the user
namespace: their processes keep this user's privileges, so ``SCHED_FIFO`` and
``/dev/cpu_dma_latency`` work there as on a robot PC set up for real time (a user
namespace's root has no ``CAP_SYS_NICE`` over the machine, and ``RLIMIT_RTPRIO`` cannot be
raised here).

Faults: :meth:`TwoHosts.link_down` and :meth:`TwoHosts.link_up` (``ip link set DEV down``
in the workstation's namespace; the robot's end loses its carrier).  Traffic shaping
(``tc netem``) is not available unprivileged here.

:meth:`TwoHosts.close` stops every node process, then the holders, then ends (SIGKILL) any
process still found in the hosts' network namespaces and reports it as a problem.
"""

from contextlib import contextmanager
import json
import os
from pathlib import Path
import shutil
import signal
import subprocess
import time

from ros_harness import (
    _die_with_parent,
    DomainLease,
    HarnessError,
    node_argv,
    Processes,
)

ROBOT = 'robot'
WORKSTATION = 'workstation'
#: Each host's end of the link and its address (RFC 2544 benchmarking range).
LINK = {ROBOT: ('veth-robot', '198.18.0.1/30'), WORKSTATION: ('veth-ws', '198.18.0.2/30')}
MULTICAST = '224.0.0.0/4'
#: The namespace holders sleep this long at most (s): bounded even if nothing ends them.
HOLD_S = 3600
#: Seconds a namespace operation (an ``ip`` call, a holder's start) may take.
SETUP_TIMEOUT_S = 10.0
TOOLS = ('unshare', 'nsenter', 'ip')
#: Variables of the caller's environment that would change discovery or transports.
UNSET = ('ROS_LOCALHOST_ONLY', 'ROS_STATIC_PEERS', 'FASTRTPS_DEFAULT_PROFILES_FILE',
         'FASTDDS_DEFAULT_PROFILES_FILE', 'ROS_DISCOVERY_SERVER')


def namespace_of(pid, kind='net'):
    """Return the namespace id (``net:[4026532174]``) of process ``pid``, None if it is gone."""
    try:
        return os.readlink(f'/proc/{pid}/ns/{kind}')
    except OSError:
        return None


def lease_profile(directory, lease_s):
    """Write a Fast DDS profile: every participant's lease ``lease_s``, announced each 1/8.

    The default participant profile (``is_default_profile``), which Fast DDS 2 loads from
    ``FASTRTPS_DEFAULT_PROFILES_FILE`` and rmw_fastrtps completes with the ROS settings
    (discovery range, static peers, transports).  Return its path.
    """
    def duration(name, seconds):
        whole, fraction = divmod(seconds, 1.0)
        return (f'<{name}><sec>{int(whole)}</sec><nanosec>{round(fraction * 1e9)}</nanosec>'
                f'</{name}>')

    path = Path(directory) / 'fastdds_lease.xml'
    path.write_text(
        '<?xml version="1.0" encoding="UTF-8"?>\n'
        '<dds xmlns="http://www.eprosima.com"><profiles>'
        '<participant profile_name="two_hosts" is_default_profile="true"><rtps><builtin>'
        f'<discovery_config>{duration("leaseDuration", lease_s)}'
        f'{duration("leaseAnnouncement", lease_s / 8)}</discovery_config>'
        '</builtin></rtps></participant></profiles></dds>\n')
    return path


class Host:
    """One host: the holder process of its namespaces, and its end of the link.

    ``user``: the holder's namespaces include a user namespace (entered too).
    """

    def __init__(self, name, holder, user=True):
        self.name = name
        self.holder = holder
        self.user = user
        self.device, self.address = LINK[name]

    @property
    def pid(self):
        """The holder's process id (its namespaces are the host's)."""
        return self.holder.pid

    @property
    def ip_address(self):
        """The host's address on the link, without the prefix length."""
        return self.address.split('/')[0]

    def enter(self, argv, cwd=None):
        """Return ``argv`` run inside the host's namespaces (``nsenter``, no fork)."""
        wd = [f'--wd={cwd}'] if cwd is not None else []
        user = ['--user', '--preserve-credentials'] if self.user else []
        return ['nsenter', f'--target={self.pid}', *user, '--net', '--mount', *wd, '--',
                *map(str, argv)]

    def run(self, *argv, timeout=SETUP_TIMEOUT_S):
        """Run a command inside the host; return its stdout, or raise naming the failure."""
        try:
            done = subprocess.run(self.enter(argv), capture_output=True, text=True,
                                  timeout=timeout, stdin=subprocess.DEVNULL)
        except subprocess.TimeoutExpired:
            raise HarnessError(f'{self.name}: {" ".join(argv)} took over {timeout} s') from None
        if done.returncode:
            raise HarnessError(f'{self.name}: {" ".join(argv)} failed ({done.returncode}): '
                               f'{done.stderr.strip()}')
        return done.stdout

    def ip(self, *args):
        """Run ``ip ARGS`` in the host's network namespace; return its stdout."""
        return self.run('ip', *args)

    def links(self):
        """Return ``{name: operstate}`` of the host's network devices."""
        return {link['ifname']: link.get('operstate')
                for link in json.loads(self.ip('-json', 'link', 'show'))}

    def counters(self):
        """Return ``(rx_bytes, tx_bytes)`` of the host's end of the link."""
        link, = json.loads(self.ip('-json', '-statistics', 'link', 'show', 'dev', self.device))
        stats = link['stats64']
        return stats['rx']['bytes'], stats['tx']['bytes']


class TwoHosts(Processes):
    """A robot PC and a workstation on one machine (see the module docstring).

    Always end with :meth:`close`, which stops everything and returns the problems found.

    :param tmp_dir: directory for logs and captured output.
    :param sigint_timeout: seconds a process group gets to end after SIGINT.
    :param sigterm_timeout: seconds after SIGTERM before SIGKILL.
    :param user_namespace: make the hosts in a user namespace (unprivileged); False, for
        root only: without one (real-time scheduling allowed, see the module docstring).
    :param multicast: route multicast over the link (discovery by multicast); False: no
        route for it, discovery only by ``ROS_STATIC_PEERS`` (:meth:`static_peers`).
    :param lease_s: the participants' lease duration (s; they announce themselves every
        eighth of it), by a default Fast DDS profile (:func:`lease_profile`); None: Fast
        DDS's (20 s, every 3 s).
    """

    def __init__(self, tmp_dir, sigint_timeout=10.0, sigterm_timeout=5.0, user_namespace=True,
                 multicast=True, lease_s=None):
        missing = [tool for tool in TOOLS if shutil.which(tool) is None]
        if missing:
            raise HarnessError(f'two hosts need {", ".join(missing)} (util-linux, iproute2)')
        if not user_namespace and os.geteuid() != 0:
            raise HarnessError('two hosts without a user namespace need root')
        self.user_namespace = user_namespace
        self.multicast = multicast
        tmp_dir = Path(tmp_dir)
        self.log_dir = tmp_dir / 'ros_log'
        self.log_dir.mkdir(parents=True, exist_ok=True)
        self._lease = DomainLease()
        self.domain_id = self._lease.domain_id
        env = {k: v for k, v in os.environ.items() if k not in UNSET}
        env.update(
            ROS_DOMAIN_ID=str(self.domain_id),
            ROS_AUTOMATIC_DISCOVERY_RANGE='SUBNET',
            FASTDDS_BUILTIN_TRANSPORTS='UDPv4',
            ROS_LOG_DIR=str(self.log_dir),
            PYTHONUNBUFFERED='1',
            RCUTILS_COLORIZED_OUTPUT='0',
        )
        if lease_s is not None:
            env['FASTRTPS_DEFAULT_PROFILES_FILE'] = str(lease_profile(tmp_dir, lease_s))
        super().__init__(tmp_dir, env, sigint_timeout, sigterm_timeout,
                         pass_fds=(self._lease.fd,))
        self.hosts = {}
        self._namespaces = set()
        self._closed = False
        try:
            self._build()
        except BaseException:
            self._end_holders()
            self._lease.release()
            raise

    # -- the namespaces ---------------------------------------------------------------------

    def _holder(self, argv, *others):
        """Start a holder ``argv``; return it once its network namespace is none of ``others``.

        (``nsenter`` starts in this process' namespace, ``unshare`` then makes the new one.)
        """
        holder = subprocess.Popen(argv, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                  stderr=subprocess.PIPE, start_new_session=True,
                                  preexec_fn=_die_with_parent)
        deadline = time.monotonic() + SETUP_TIMEOUT_S
        while namespace_of(holder.pid) in (None, *others):
            if holder.poll() is not None:
                raise HarnessError(f'{" ".join(argv)} failed ({holder.returncode}): '
                                   f'{holder.stderr.read().decode(errors="replace").strip()}')
            if time.monotonic() > deadline:
                holder.kill()
                raise HarnessError(f'{" ".join(argv)}: no namespace after {SETUP_TIMEOUT_S} s')
            time.sleep(0.01)
        self._namespaces.add(namespace_of(holder.pid))
        return holder

    def _build(self):
        own = namespace_of(os.getpid())
        user = ['--user', '--map-root-user'] if self.user_namespace else []
        holder = ['unshare', '--net', '--mount', '--propagation', 'private', 'sleep',
                  str(HOLD_S)]
        robot = Host(ROBOT, self._holder([holder[0], *user, *holder[1:]], own),
                     self.user_namespace)
        self.hosts[ROBOT] = robot
        if self.user_namespace:    # the workstation's namespaces owned by the robot's user
            holder = ['nsenter', f'--target={robot.pid}', '--user',
                      '--preserve-credentials', '--', *holder]
        workstation = Host(WORKSTATION, self._holder(holder, own, namespace_of(robot.pid)),
                           self.user_namespace)
        self.hosts[WORKSTATION] = workstation
        robot.ip('link', 'add', robot.device, 'type', 'veth', 'peer', 'name',
                 workstation.device, 'netns', str(workstation.pid))
        for host in (robot, workstation):
            host.run('mount', '-t', 'tmpfs', '-o', 'size=512m,mode=1777', 'tmpfs', '/dev/shm')
            host.ip('link', 'set', 'lo', 'up')
            host.ip('address', 'add', host.address, 'dev', host.device)
            if not self.multicast:  # no socket of the host may join a multicast group
                host.run('sh', '-c', 'echo 0 > /proc/sys/net/ipv4/igmp_max_memberships')
            host.ip('link', 'set', host.device, 'up')
            devices = set(host.links())
            if devices != {'lo', host.device}:
                raise HarnessError(f'{host.name} has devices {sorted(devices)}, not only lo '
                                   f'and {host.device}')
        self._wait_carrier()

    def _wait_carrier(self):
        """Wait until both ends of the link are up (operstate UP), multicast routed.

        (A device taken down loses its routes: the multicast route is set again.)
        """
        for host in self.hosts.values() if self.multicast else ():
            host.ip('route', 'replace', MULTICAST, 'dev', host.device)
        deadline = time.monotonic() + SETUP_TIMEOUT_S
        while not all(host.links()[host.device] == 'UP' for host in self.hosts.values()):
            if time.monotonic() > deadline:
                raise HarnessError(f'the link is not up after {SETUP_TIMEOUT_S} s: '
                                   f'{[h.links() for h in self.hosts.values()]}')
            time.sleep(0.02)

    # -- processes --------------------------------------------------------------------------

    def start(self, host, executable, *args, name=None, params=None, params_file=None,
              remap=None, ros_args=(), env=None, cwd=None, expect_exit=False):
        """Start a node process on ``host`` (:data:`ROBOT`, :data:`WORKSTATION`); return it.

        The command is :func:`ros_harness.node_argv`'s.  Nothing waits for discovery: the
        test's probe is not on either host; wait on what the processes write
        (:meth:`ros_harness.Processes.wait_until`).
        """
        argv = node_argv(executable, args, params, params_file, remap, ros_args)
        return self.start_argv(host, name or Path(str(executable)).name, argv, env, cwd,
                               expect_exit)

    def start_argv(self, host, name, argv, env=None, cwd=None, expect_exit=False):
        """Start the command line ``argv`` on ``host`` as process ``name``; return it."""
        cwd = Path(cwd or self.tmp_dir)
        return self.spawn(f'{host}_{name}', self.hosts[host].enter(argv, cwd), env, cwd,
                          expect_exit)

    # -- the link ---------------------------------------------------------------------------

    def link_down(self):
        """Take the link down (the workstation's end; the robot's loses its carrier)."""
        host = self.hosts[WORKSTATION]
        host.ip('link', 'set', host.device, 'down')

    def link_up(self):
        """Bring the link up again; return once both ends are up, multicast routed."""
        host = self.hosts[WORKSTATION]
        host.ip('link', 'set', host.device, 'up')
        self._wait_carrier()

    @contextmanager
    def link_cut(self):
        """Take the link down for the block; it is up again after it, whatever happens."""
        self.link_down()
        try:
            yield
        finally:
            self.link_up()

    def static_peers(self, host):
        """Return the environment of ``host``'s processes for discovery by static peers only.

        ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` with the other host's address in
        ``ROS_STATIC_PEERS``: the two hosts find each other without multicast, and
        nothing else.
        """
        other = next(h for name, h in self.hosts.items() if name != host)
        return {'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST',
                'ROS_STATIC_PEERS': other.ip_address}

    def counters(self, host=ROBOT):
        """Return ``(rx_bytes, tx_bytes)`` of ``host``'s end of the link."""
        return self.hosts[host].counters()

    # -- teardown ---------------------------------------------------------------------------

    def _end_holders(self):
        for host in self.hosts.values():
            if host.holder.poll() is None:
                host.holder.kill()
            host.holder.wait(SETUP_TIMEOUT_S)
            host.holder.stderr.close()

    def _strays(self):
        """Return the pids of processes (not zombies) in the hosts' network namespaces."""
        found = []
        for entry in Path('/proc').iterdir():
            if entry.name.isdigit() and namespace_of(entry.name) in self._namespaces:
                try:
                    state = (entry / 'stat').read_text().rsplit(')', 1)[1].split()[0]
                except (OSError, IndexError):
                    continue
                if state != 'Z':
                    found.append(int(entry.name))
        return found

    def close(self):
        """Stop every process and the hosts; release the domain; return the problems found.

        Safe to call more than once: later calls return an empty list.
        """
        if self._closed:
            return []
        self._closed = True
        try:
            problems = self.problems()
            self._end_holders()
            strays = self._strays()
            for pid in strays:
                try:
                    os.kill(pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
            if strays:
                problems.append(f"processes {strays} outlived the test in the hosts' "
                                'namespaces; ended by SIGKILL')
        finally:
            self._lease.release()
        return problems
