"""``fes capture-lsl CAPTURE --name STREAM``: a sampled current capture (a DAQ
or sound card on the electrode loads, ``hal.capture_file``) turned into an
LSL marker stream of the pulses it shows, ``pulse ch<N> <mA> mA <µs> us``,
stamped on the LSL clock: what a lab's capture app publishes for a bench
(``fes bench --link ... --pulses lsl:STREAM``) or a recorder (LabRecorder).

A live capture (raw + sidecar) is tailed until Ctrl-C; a WAV is played through
once."""

from __future__ import annotations

import argparse
import signal
import sys
import time
from pathlib import Path

from hal.capture_file import CaptureSource
from hal.process_exit import exit_with
from hal.source_clock import SourceClockMap

POLL_S = 0.005


def marker(channel: int, amplitude_ma: float, width_us: float | None) -> str:
    text = f"pulse ch{channel} {amplitude_ma:g} mA"
    return text if width_us is None else f"{text} {width_us:g} us"


def _stop_on_signals() -> None:
    """Ctrl-C and SIGTERM end the tailing with the published count. Set
    explicitly: Python installs its Ctrl-C handler only if SIGINT was not
    ignored when it started, and a shell ignores SIGINT for the jobs it starts
    in the background (``fes capture-lsl ... &``, a lab's launcher): such a
    publisher could then only be killed, without its last line (found when
    the tests ran from a background job)."""

    def stop(_signum: int, _frame: object) -> None:
        raise KeyboardInterrupt

    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, stop)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="fes capture-lsl", description=__doc__)
    parser.add_argument("capture", type=Path, help="capture file (raw with sidecar, or WAV)")
    parser.add_argument("--name", default="fes-capture-pulses", help="the LSL stream's name")
    parser.add_argument("--ma-per-count", type=float, help="for a plain WAV without a sidecar")
    args = parser.parse_args(argv)
    try:
        source = CaptureSource(args.capture, args.ma_per_count)
    except (OSError, ValueError) as exc:
        print(f"fes capture-lsl: {exc}", file=sys.stderr)
        return 2
    from hal.lsl import pylsl  # only when a capture opened

    _stop_on_signals()

    info = pylsl.StreamInfo(
        args.name, "Markers", 1, pylsl.IRREGULAR_RATE, pylsl.cf_string, args.name
    )
    outlet = pylsl.StreamOutlet(info)
    clock = SourceClockMap()
    wav = args.capture.suffix.lower() == ".wav"
    print(f"capture-lsl: {args.capture} -> LSL {args.name}", flush=True)
    published = 0
    try:
        while True:
            pulses = source.poll()
            clock.observe(source.now_s(), pylsl.local_clock())
            for p in pulses:
                outlet.push_sample(
                    [marker(p.channel, p.amplitude_ma, p.width_us)], clock.to_local(p.t_s)
                )
                published += 1
            if wav and not pulses and source.exhausted:
                break
            time.sleep(POLL_S)
    except KeyboardInterrupt:
        pass
    finally:
        source.close()
    print(f"capture-lsl: {published} pulses published", flush=True)
    return 0


if __name__ == "__main__":
    exit_with(main())
