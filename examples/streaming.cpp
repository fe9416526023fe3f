// SPDX-License-Identifier: MIT
// facecap_pcl example: a live-capture loop with the frame-by-frame cleaner.
//   streaming TAKE [LOOKAHEAD]
// Plays TAKE back one frame at a time, labeled and unlabeled points
// together, as a capture system would deliver them, and prints the latency,
// the cost per frame and what the cleaner did.
#include <facecap_pcl/facecap_pcl.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <exception>

int main(int argc, char** argv) {
    if (argc < 2 || argc > 3) {
        std::fprintf(stderr, "usage: %s TAKE [LOOKAHEAD]\n", argv[0]);
        return 2;
    }
    try {
        const facecap_pcl::Take take = facecap_pcl::io::read(argv[1]);
        facecap_pcl::OnlineOptions options;
        if (argc == 3) options.lookahead = std::atoi(argv[2]);
        facecap_pcl::OnlineCleaner cleaner(take, options);
        const std::size_t nu = take.num_unlabeled();
        std::vector<double> unlabeled;
        std::size_t out_frames = 0, labeled = 0, filled = 0;
        auto count = [&](const facecap_pcl::OnlineFrame& f) {
            ++out_frames;
            for (auto flag : f.flags) {
                labeled += (flag & facecap_pcl::kLabeled) != 0;
                filled += (flag & facecap_pcl::kFilled) != 0;
            }
        };
        const auto start = std::chrono::steady_clock::now();
        for (std::size_t f = 0; f < take.num_frames(); ++f) {
            unlabeled.clear();
            for (std::size_t u = 0; u < nu; ++u) {
                const auto p = take.unlabeled_at(f, u);
                if (p.allFinite()) unlabeled.insert(unlabeled.end(), p.data(), p.data() + 3);
            }
            const auto out = cleaner.push(take.frame(f).data(), unlabeled.data(), unlabeled.size() / 3);
            if (out) count(*out);
        }
        for (const auto& f : cleaner.flush()) count(f);
        const double us = std::chrono::duration<double, std::micro>(std::chrono::steady_clock::now() - start).count();
        std::printf(
                "%s: %zu frames in, %zu out, latency %d frames, %.0f us per frame; %zu samples labeled, %zu filled\n",
                argv[1], take.num_frames(), out_frames, options.lookahead, us / static_cast<double>(take.num_frames()),
                labeled, filled);
        return out_frames == take.num_frames() ? 0 : 1;
    } catch (const std::exception& e) {
        std::fprintf(stderr, "streaming: %s\n", e.what());
        return 1;
    }
}
