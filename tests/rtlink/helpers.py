"""The robot server and the lossy proxy as processes of their own (see embodied_algos.rtlink.launch)."""

from embodied_algos.rtlink.launch import ProxyProcess as Proxy
from embodied_algos.rtlink.launch import ServerProcess as Server

__all__ = ["Proxy", "Server"]
