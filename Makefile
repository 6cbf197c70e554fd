# tagsight: the two commands a newcomer needs are `make demo` and `make test`.
#
# make deps   install the Debian packages the build and the tests need, only those missing
# make demo   build, start the R420 emulator, run an inventory against it, print the reads
# make test   deps, then format check, clippy (no warnings), the whole test suite
# make bench  the decode benchmarks (criterion) and the sllurp baseline, same sitting
# make fuzz   run each cargo-fuzz target for FUZZ_SECONDS (needs cargo-fuzz)

SHELL := /bin/bash
DEBIAN_PACKAGES := pkg-config clang libclang-dev libopencv-dev libturbojpeg0-dev tshark
SUDO := $(shell [ "$$(id -u)" = 0 ] || echo sudo)
CARGO ?= cargo
FUZZ_SECONDS ?= 60
DEMO_ADDR ?= 127.0.0.1:15084

.PHONY: deps demo test bench fuzz clean

deps:
	@missing=""; \
	for p in $(DEBIAN_PACKAGES); do dpkg -s $$p >/dev/null 2>&1 || missing="$$missing $$p"; done; \
	if [ -n "$$missing" ]; then \
	  echo "installing Debian packages:$$missing"; \
	  $(SUDO) apt-get update -q && \
	  echo "wireshark-common wireshark-common/install-setuid boolean false" | $(SUDO) debconf-set-selections && \
	  $(SUDO) env DEBIAN_FRONTEND=noninteractive apt-get install -y -q --no-install-recommends $$missing; \
	fi

test: deps
	$(CARGO) fmt --all -- --check
	$(CARGO) clippy --workspace --all-targets --locked -- -D warnings
	$(CARGO) test --workspace --locked

demo: deps
	$(CARGO) build --release --locked --bin tagsight
	@set -e; \
	log=$$(mktemp); \
	./target/release/tagsight emulate --listen $(DEMO_ADDR) --tags 5 --hop-table china 2>$$log & emu=$$!; \
	trap 'kill $$emu 2>/dev/null; rm -f $$log' EXIT; \
	for i in $$(seq 50); do grep -q "listening on" $$log && break; sleep 0.1; done; \
	echo "== emulated R420 at $(DEMO_ADDR); 20 reads from tagsight inventory:"; \
	./target/release/tagsight inventory --reader $(DEMO_ADDR) --count 20 --format json

bench: deps
	$(CARGO) bench -p llrp --bench decode
	@python3 -c 'import sllurp' 2>/dev/null || pip install -q sllurp==3.0.5
	python3 benches/sllurp_baseline.py

fuzz:
	@command -v cargo-fuzz >/dev/null || $(CARGO) install cargo-fuzz
	cd fuzz && for t in decode_message framer capture; do \
	  mkdir -p corpus/$$t && cp -n seeds/$$t/* corpus/$$t/ 2>/dev/null; \
	  RUSTC_BOOTSTRAP=1 cargo fuzz run $$t corpus/$$t -- -max_total_time=$(FUZZ_SECONDS) || exit 1; \
	done

clean:
	$(CARGO) clean
