#!/usr/bin/env python3
"""Breaks a perf profile of the served path into phases: where the server's CPU goes per call.

Record with call graphs (the `profiling` build has line tables), then feed `perf script` to this
script, keeping the threads of one side only (the grpc bench's server runs on its tokio workers,
`tokio-rt-worker`; its client on the main thread):

    cargo bench -p explorer-tests --bench grpc --profile profiling --no-run
    perf record -F 1999 -e cpu-clock --call-graph dwarf,32768 -o out/perf/p.data -- \
        target/profiling/deps/grpc-<hash> --bench --only packed256
    perf script -i out/perf/p.data --comm tokio-rt-worker -F tid,ip,sym \
        | scripts/profile-breakdown.py [--per-call-us MICROSECONDS]

Each sample goes to the phase of the frame nearest its leaf that names one (so a memmove or a
malloc counts for the phase that called it, and a kernel send for the socket). With
`--per-call-us`, the shares are also given as µs of one call's server CPU.
"""

import argparse
import re
import sys
from collections import Counter

# (phase, pattern), tried in this order on each frame from the leaf up; the first frame that
# matches any pattern names the sample's phase.
PHASES = [
    ("model step", r"explorer_model::"),
    ("encode reply", r"ColumnsBuilder|Row::step|Batch::finish|ProstEncoder|EncodeBody|"
                     r"prost::encoding::.*encode|Message>::encode|encoded_len|encode_varint|"
                     r"explorer_proto::convert"),
    ("decode request", r"ProstDecoder|merge_field|prost::encoding::.*merge|decode_varint|"
                       r"DecodeBuf|Streaming<.*>::|tonic::codec::decode"),
    ("validate (ids, actions)", r"parse_id|from_ascii_radix|EpisodeTable|hash_one|CharSearcher|"
                                r"parse_action|batch::Batch::lock|validate|batch_item"),
    ("episode locks", r"Mutex|RawMutex|parking_lot|lock_contended|futex_wake"),
    ("tonic/hyper/h2", r"^h2::|^hyper::|^hyper_util::|^http::|^tonic::|hpack|tower::"),
    ("socket syscalls (kernel TCP)", r"tcp_|sock_|__sys_|sendmsg|recvmsg|_copy_to_iter|"
                                     r"_copy_from_iter|ip_|__netif|net_rx|skb"),
    ("scheduling, wake-ups, epoll", r"finish_task_switch|schedule|futex|epoll|try_to_wake_up|"
                                    r"_raw_spin_unlock|tokio::runtime|tokio::sync|"
                                    r"exit_to_user_mode|syscall_exit"),
    ("allocator, page faults", r"_rjem|exc_page_fault|mmap|madvise|clear_page"),
]
COMPILED = [(name, re.compile(p)) for name, p in PHASES]


def samples(lines):
    """Yields each sample's frames (symbol names, leaf first)."""
    frames = None
    for line in lines:
        line = line.rstrip("\n")
        if not line.strip():
            if frames is not None:
                yield frames
            frames = None
        elif not line.startswith("\t"):
            frames = []
        elif frames is not None:
            parts = line.strip().split(None, 1)
            frames.append(parts[1] if len(parts) > 1 else "")
    if frames is not None:
        yield frames


def phase(frames):
    for frame in frames:
        for name, pattern in COMPILED:
            if pattern.search(frame):
                return name
    return "other"


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--per-call-us", type=float, help="server CPU µs of one call")
    args = ap.parse_args()
    counts = Counter(phase(f) for f in samples(sys.stdin))
    total = sum(counts.values())
    if total == 0:
        sys.exit("no samples on stdin")
    print(f"{total} samples")
    order = [name for name, _ in PHASES] + ["other"]
    for name in order:
        share = counts[name] / total
        extra = f"  {share * args.per_call_us:7.1f} µs/call" if args.per_call_us else ""
        print(f"{name:32s} {100 * share:5.1f} %{extra}")


if __name__ == "__main__":
    main()
