# tagsight: the two commands a newcomer needs are `make demo` and `make test`.
#
# make deps   install the Debian packages the build and the tests need, only those missing,
#             and the Python iceoryx2 bindings (pip, non-fatal when offline)
# make demo   build, start the R420 emulator, run an inventory against it, print the reads
# make test   deps, then format check, clippy (no warnings), the whole test suite
# make bench  the decode and camera-conversion benchmarks (criterion) and the sllurp baseline
# make fuzz   run each cargo-fuzz target for FUZZ_SECONDS (needs cargo-fuzz): fuzz/ (llrp) and
#             fuzz/tagsight/ (the tagsight crate's file decoders)
# make release  build the release binary, as yourself: $(TARGET_DIR)/release/tagsight
# make install  install that binary with the systemd unit, the sysusers and tmpfiles files and
#             the example configuration (PREFIX, DESTDIR, SYSCONFDIR aware; an existing
#             /etc/tagsight/tagsight.toml is never overwritten). It never builds: run
#             `make release` first as yourself, then `sudo make install` (root's PATH has no
#             rustup cargo, and a root build would leave root-owned files in target/)
# make uninstall  remove what install put in place, except the configuration
# make experiments  release build, then `tagsight experiment focus` (thesis Fig. 3.18-3.22, 5 seeds
#             of 30 s): sessions and files under $(TARGET_DIR)/experiments, the tables into
#             docs/RESULTS.md, the figures into docs/results/
# make experiment-family  release build, then `tagsight experiment family` (issue 12: randomised
#             gantries, delta_roi chosen on FAMILY_TRAIN training scenes, reported on FAMILY_HELD_OUT
#             held-out ones and the named variants) into docs/RESULTS.md
# make calibrate  regenerate every file in config/calibration/ through the calibration tools
#             from simulated calibration sessions with an installer's errors
#             (`tagsight calibrate all --out config/calibration --seed $(CALIBRATE_SEED)`);
#             prints each calibration's error against the simulator's truth

SHELL := /bin/bash
# linux-libc-dev: <linux/videodev2.h>, which the v4l crate binds at build time (bindgen).
# libturbojpeg0-dev: the simulator's MJPG encoder (src/sim/jpeg.rs).
# fonts-dejavu-core: the TrueType font the evaluation's plots are labelled with (src/eval/plot.rs).
# nec2c: the NEC2 method-of-moments solver the tag radiation patterns come from (src/antenna/run.rs).
DEBIAN_PACKAGES := pkg-config clang libclang-dev libopencv-dev libturbojpeg0-dev tshark linux-libc-dev fonts-dejavu-core nec2c
SUDO := $(shell [ "$$(id -u)" = 0 ] || echo sudo)
CARGO ?= cargo
FUZZ_SECONDS ?= 60
DEMO_ADDR ?= 127.0.0.1:15084
# Must equal the iceoryx2 crate's version in Cargo.toml (docs/IPC.md).
ICEORYX2_VERSION := 0.10.0
PIP_FLAGS ?= --disable-pip-version-check

# Install locations (GNU conventions). Units, sysusers.d and tmpfiles.d under PREFIX/lib are on
# systemd's search paths for PREFIX /usr/local and /usr.
PREFIX ?= /usr/local
DESTDIR ?=
BINDIR ?= $(PREFIX)/bin
SYSCONFDIR ?= /etc
UNITDIR ?= $(PREFIX)/lib/systemd/system
SYSUSERSDIR ?= $(PREFIX)/lib/sysusers.d
TMPFILESDIR ?= $(PREFIX)/lib/tmpfiles.d
CONFDIR := $(SYSCONFDIR)/tagsight
TARGET_DIR ?= $(or $(CARGO_TARGET_DIR),target)
# The binary install-files copies (install builds it first).
INSTALL_BIN ?= $(TARGET_DIR)/release/tagsight

.PHONY: deps demo test bench fuzz clean release install install-files uninstall calibrate experiments experiment-family

deps:
	@missing=""; \
	for p in $(DEBIAN_PACKAGES); do dpkg -s $$p >/dev/null 2>&1 || missing="$$missing $$p"; done; \
	command -v systemd-analyze >/dev/null 2>&1 || missing="$$missing systemd"; \
	if [ -n "$$missing" ]; then \
	  echo "installing Debian packages:$$missing"; \
	  $(SUDO) apt-get update -q && \
	  echo "wireshark-common wireshark-common/install-setuid boolean false" | $(SUDO) debconf-set-selections && \
	  $(SUDO) env DEBIAN_FRONTEND=noninteractive apt-get install -y -q --no-install-recommends $$missing; \
	fi
	@# The Python iceoryx2 bindings, same release as the Rust crate: tests/publish.rs runs
	@# examples/subscribe.py with them (and skips, saying why, when they are missing).
	@python3 -c 'import importlib.metadata as m, sys; sys.exit(m.version("iceoryx2") != "$(ICEORYX2_VERSION)")' 2>/dev/null || \
	  python3 -m pip install -q $(PIP_FLAGS) iceoryx2==$(ICEORYX2_VERSION) 2>/dev/null || \
	  echo "note: pip install iceoryx2==$(ICEORYX2_VERSION) failed; the Python interop test will be skipped"
	@# sllurp 3.0.5, a third-party LLRP client: tests/emulator.rs runs tests/sllurp_client.py
	@# (sllurp's own LLRPReaderClient) against the emulator, and skips, saying why, without it.
	@python3 -c 'import importlib.metadata as m, sys; sys.exit(m.version("sllurp") != "3.0.5")' 2>/dev/null || \
	  python3 -m pip install -q $(PIP_FLAGS) sllurp==3.0.5 2>/dev/null || \
	  echo "note: pip install sllurp==3.0.5 failed; the sllurp interop test will be skipped"

test: deps
	$(CARGO) fmt --all -- --check
	$(CARGO) clippy --workspace --all-targets --locked -- -D warnings
	$(CARGO) test --workspace --locked

demo: deps
	$(CARGO) build --release --locked --bin tagsight
	@set -e; \
	bin=$(TARGET_DIR)/release/tagsight; out=$(TARGET_DIR)/demo; mkdir -p $$out; \
	echo "== simulating the conveyor scene (thesis Sec. 3.5.4), 20 s -> $$out/conveyor"; \
	rm -rf $$out/conveyor; $$bin simulate conveyor --out $$out/conveyor --duration 20 >/dev/null; \
	$$bin subscribe reads --prefix tagsight-demo/ --count 10 --timeout 60 > $$out/reads.jsonl & r=$$!; \
	$$bin subscribe status --prefix tagsight-demo/ --count 5 --timeout 60 > $$out/status.jsonl & s=$$!; \
	$$bin subscribe identities --prefix tagsight-demo/ --count 2000 --timeout 60 > $$out/identities.jsonl 2> $$out/identities.log & i=$$!; \
	$$bin subscribe roi_events --prefix tagsight-demo/ --count 1000 --timeout 60 > $$out/roi_events.jsonl 2> $$out/roi_events.log & e=$$!; \
	trap 'kill $$r $$s $$i $$e 2>/dev/null || true' EXIT; \
	sleep 0.5; \
	echo "== the daemon (config/demo.toml) on the session at 2x real time; what it did:"; \
	$$bin replay $$out/conveyor --config config/demo.toml --speed 2; \
	wait $$r $$s || true; kill $$i $$e 2>/dev/null || true; \
	echo "== the first 10 reads a subscriber of tagsight-demo/reads received:"; cat $$out/reads.jsonl; \
	echo "== the last status a subscriber of tagsight-demo/status received:"; tail -n 1 $$out/status.jsonl; \
	echo "== RF-Focus identities a subscriber of tagsight-demo/identities received (first 5 in the ROI):"; \
	grep '"in_roi":true' $$out/identities.jsonl | head -n 5 || true; \
	echo "== ROI events a subscriber of tagsight-demo/roi_events received (first 6 of $$(wc -l < $$out/roi_events.jsonl)):"; \
	head -n 6 $$out/roi_events.jsonl || true; \
	echo "== the focus task judged against the simulator's truth.json (tagsight eval; plots in $$out/eval):"; \
	$$bin eval $$out/conveyor --config config/demo.toml --out $$out/eval; \
	echo "== its ROI events, one row per object pass, judged against the truth ($$out/eval/roi_events.txt):"; \
	cat $$out/eval/roi_events.txt

# The simulated calibration sessions are written here (a fixed path, so that the files' headers
# are reproducible); the seed of the installer's errors.
CALIBRATE_WORK ?= /tmp/tagsight-calibration
CALIBRATE_SEED ?= 1
calibrate:
	$(CARGO) build --locked --bin tagsight
	$(TARGET_DIR)/debug/tagsight calibrate all --out config/calibration --seed $(CALIBRATE_SEED) \
	  --work $(CALIBRATE_WORK) >/dev/null

bench: deps
	$(CARGO) bench -p llrp --bench decode
	$(CARGO) bench --bench camera_convert
	@python3 -c 'import sllurp' 2>/dev/null || pip install -q sllurp==3.0.5
	python3 benches/sllurp_baseline.py

fuzz:
	@command -v cargo-fuzz >/dev/null || $(CARGO) install cargo-fuzz
	cd fuzz && for t in decode_message framer capture; do \
	  mkdir -p corpus/$$t && cp -n seeds/$$t/* corpus/$$t/ 2>/dev/null; \
	  RUSTC_BOOTSTRAP=1 cargo fuzz run $$t corpus/$$t -- -max_total_time=$(FUZZ_SECONDS) || exit 1; \
	done
	cd fuzz/tagsight && for t in avi_index frames_csv manifest config; do \
	  mkdir -p corpus/$$t && cp -n seeds/$$t/* corpus/$$t/ 2>/dev/null; \
	  RUSTC_BOOTSTRAP=1 cargo fuzz run --fuzz-dir . $$t corpus/$$t -- -max_total_time=$(FUZZ_SECONDS) || exit 1; \
	done

release:
	$(CARGO) build --release --locked --bin tagsight

# Installs the binary `make release` built; refuses, saying so, when there is none.
install: install-files

install-files:
	@[ -x "$(INSTALL_BIN)" ] || { echo "make install: no $(INSTALL_BIN); build it first as yourself with 'make release', then run 'sudo make install'" >&2; exit 1; }
	install -D -m 0755 $(INSTALL_BIN) $(DESTDIR)$(BINDIR)/tagsight
	install -d -m 0755 $(DESTDIR)$(UNITDIR) $(DESTDIR)$(CONFDIR)/calibration
	sed -e 's|/usr/local/bin/tagsight|$(BINDIR)/tagsight|g' -e 's|/etc/tagsight/|$(CONFDIR)/|g' \
	  systemd/tagsight.service > $(DESTDIR)$(UNITDIR)/tagsight.service
	chmod 0644 $(DESTDIR)$(UNITDIR)/tagsight.service
	install -D -m 0644 systemd/tagsight.sysusers $(DESTDIR)$(SYSUSERSDIR)/tagsight.conf
	install -D -m 0644 systemd/tagsight.tmpfiles $(DESTDIR)$(TMPFILESDIR)/tagsight.conf
	install -m 0644 config/tagsight.toml $(DESTDIR)$(CONFDIR)/tagsight.toml.example
	@for f in config/tagsight.toml config/calibration/*; do \
	  dest=$(DESTDIR)$(CONFDIR)/$${f#config/}; \
	  if [ -e "$$dest" ]; then echo "keeping the existing $$dest"; \
	  else install -m 0644 "$$f" "$$dest"; fi; \
	done
	@if [ -z "$(DESTDIR)" ] && [ -d /run/systemd/system ]; then \
	  systemd-sysusers $(SYSUSERSDIR)/tagsight.conf && \
	  systemd-tmpfiles --create $(TMPFILESDIR)/tagsight.conf && \
	  systemctl daemon-reload && \
	  echo "installed; start it with: systemctl enable --now tagsight"; \
	else \
	  echo "installed under '$(DESTDIR)'; on the target run: systemd-sysusers; systemd-tmpfiles --create; systemctl daemon-reload; systemctl enable --now tagsight"; \
	fi

uninstall:
	rm -f $(DESTDIR)$(BINDIR)/tagsight $(DESTDIR)$(UNITDIR)/tagsight.service \
	  $(DESTDIR)$(SYSUSERSDIR)/tagsight.conf $(DESTDIR)$(TMPFILESDIR)/tagsight.conf \
	  $(DESTDIR)$(CONFDIR)/tagsight.toml.example
	@echo "kept $(CONFDIR) and the tagsight user"

clean:
	$(CARGO) clean

# The RF-Focus experiments (docs/RESULTS.md). The binary is copied first: other builds may
# replace $(TARGET_DIR)/release/tagsight while the run goes on.
EXPERIMENTS_OUT ?= $(TARGET_DIR)/experiments
experiments: deps
	$(CARGO) build --release --locked --bin tagsight
	mkdir -p $(EXPERIMENTS_OUT)
	cp $(TARGET_DIR)/release/tagsight $(EXPERIMENTS_OUT)/tagsight
	$(EXPERIMENTS_OUT)/tagsight experiment focus --config config/demo.toml --out $(EXPERIMENTS_OUT) --doc docs/RESULTS.md

# RF-Focus on randomised gantries (issue 12): delta_roi chosen on training scenes, figures on
# held-out scenes and the named variants, with bootstrap intervals, into docs/RESULTS.md.
FAMILY_TRAIN ?= 8
FAMILY_HELD_OUT ?= 12
FAMILY_VARIANT_SEEDS ?= 4
FAMILY_DURATION ?= 40
experiment-family: deps
	$(CARGO) build --release --locked --bin tagsight
	mkdir -p $(EXPERIMENTS_OUT)-family
	cp $(TARGET_DIR)/release/tagsight $(EXPERIMENTS_OUT)-family/tagsight
	$(EXPERIMENTS_OUT)-family/tagsight experiment family --config config/demo.toml --out $(EXPERIMENTS_OUT)-family --train $(FAMILY_TRAIN) --held-out $(FAMILY_HELD_OUT) --variant-seeds $(FAMILY_VARIANT_SEEDS) --duration $(FAMILY_DURATION) --doc docs/RESULTS.md
