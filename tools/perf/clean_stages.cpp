// SPDX-License-Identifier: MIT
// facecap_pcl profiling tool: the clean's three stages one by one, timed.
//   facecap_clean_stages DAMAGED.c3d TRUTH.c3d THREADS [OUT.bin]
// Labels, fills and denoises DAMAGED with the default options (the fast
// preset with FACECAP_FAST=1 in the environment), on THREADS threads, with
// the marker mesh of TRUTH (as tools/bench.py does), and prints each stage's
// wall and CPU seconds, the RMS error against TRUTH and the samples left
// missing; and each stage's rotation fits, in a library built with
// -DFACECAP_COUNT_FITS=ON. OUT.bin, when given, receives the
// cleaned positions (frames x markers x 3 doubles), to compare two builds
// byte for byte. The takes come
// from tools/make_long_take.py (with and without --clean). Timings belong to
// docs/performance.md, never to a test.
#include <facecap_pcl/facecap_pcl.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <ctime>
#include <exception>
#include <string>

// Defined only by a library built with -DFACECAP_COUNT_FITS=ON.
extern "C" unsigned long long facecap_fit_count() __attribute__((weak));

namespace {

double wall() { return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count(); }
// The process's CPU seconds, all threads.
double cpu() { return static_cast<double>(std::clock()) / CLOCKS_PER_SEC; }

unsigned long long fits() { return facecap_fit_count ? facecap_fit_count() : 0; }

struct Clock {
    double w = wall(), c = cpu();
    unsigned long long n = fits();
    // Prints the time (and the fits) since the last call, or since construction.
    void lap(const char* stage, const std::string& what) {
        const double w1 = wall(), c1 = cpu();
        const unsigned long long n1 = fits();
        std::printf("%-8s %7.3f s wall %7.2f s CPU", stage, w1 - w, c1 - c);
        if (facecap_fit_count) std::printf(" %12llu rotation fits", n1 - n);
        std::printf("  %s\n", what.c_str());
        w = w1, c = c1, n = n1;
    }
};

}  // namespace

int main(int argc, char** argv) {
    using namespace facecap_pcl;
    if (argc != 4 && argc != 5) {
        std::fprintf(stderr, "usage: %s DAMAGED.c3d TRUTH.c3d THREADS [OUT.bin]\n", argv[0]);
        return 2;
    }
    try {
        const int threads = std::atoi(argv[3]);
        const Take damaged = io::read(argv[1]);
        const Take truth = io::read(argv[2]);
        if (truth.num_frames() != damaged.num_frames() || truth.names() != damaged.names())
            throw std::invalid_argument(std::string(argv[2]) + " is not the undamaged take of " + argv[1]);
        const MarkerMesh mesh = MarkerMesh::from_take(truth);
        const char* fast = std::getenv("FACECAP_FAST");
        CleanOptions o = fast && std::string(fast) == "1" ? CleanOptions::fast() : CleanOptions();
        o.label_options.threads = o.fill_options.threads = o.denoise_options.threads = threads;
        Clock clock;
        LabelResult labeled = label(damaged, &mesh, o.label_options);
        clock.lap("label", std::to_string(labeled.report.assignments.size()) + " fragments joined");
        GapFillResult filled = fill_gaps(std::move(labeled.take), &mesh, o.fill_options);
        clock.lap("fill", "");
        const DenoiseResult out = denoise(std::move(filled.take), &mesh, o.denoise_options);
        clock.lap("denoise", std::to_string(out.report.spikes.size()) + " spikes");
        double se = 0.0;
        std::size_t n = 0, missing = 0;
        for (std::size_t f = 0; f < out.take.num_frames(); ++f)
            for (std::size_t m = 0; m < out.take.num_markers(); ++m) {
                if (!out.take.present(f, m)) {
                    ++missing;
                } else if (truth.present(f, m)) {
                    se += (out.take.at(f, m) - truth.at(f, m)).squaredNorm();
                    ++n;
                }
            }
        std::printf("RMS error %.6f mm over %zu samples, %zu left missing\n",
                    n ? std::sqrt(se / static_cast<double>(n)) : 0.0, n, missing);
        if (argc == 5) {
            std::FILE* f = std::fopen(argv[4], "wb");
            const std::size_t count = out.take.num_frames() * out.take.num_markers() * 3;
            if (!f || std::fwrite(out.take.positions_data(), sizeof(double), count, f) != count || std::fclose(f) != 0)
                throw std::runtime_error(std::string("cannot write ") + argv[4]);
        }
        return 0;
    } catch (const std::exception& e) {
        std::fprintf(stderr, "%s: %s\n", argv[0], e.what());
        return 1;
    }
}
