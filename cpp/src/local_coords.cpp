// SPDX-License-Identifier: MIT
// facecap_pcl: local frames and neighbor predictions.
#include "facecap_pcl/local_coords.h"

#include <Eigen/Dense>
#include <Eigen/SVD>
#include <algorithm>
#include <cmath>
#include <limits>
#include <memory>
#include <stdexcept>

#include "detail/enum_names.h"
#include "detail/frame_gather.h"
#include "detail/rotations.h"
#include "facecap_pcl/rigid_fit.h"

#ifdef FACECAP_COUNT_FITS
#include <omp.h>

// A profiling build (-DFACECAP_COUNT_FITS=ON) counts the rotation fits, per
// thread in a cache line of its own; tools/perf/clean_stages reports them.
extern "C" {
unsigned long long facecap_fits_of_thread[64 * 8];
unsigned long long facecap_fit_count() {
    unsigned long long sum = 0;
    for (int t = 0; t < 64; ++t) sum += facecap_fits_of_thread[8 * t];
    return sum;
}
}
#endif

namespace facecap_pcl {
namespace {

// Counts `n` rotation fits in a profiling build; nothing otherwise.
[[gnu::always_inline]] inline void count_rotation_fits([[maybe_unused]] unsigned n) {
#ifdef FACECAP_COUNT_FITS
    facecap_fits_of_thread[8 * (omp_get_thread_num() & 63)] += n;
#endif
}

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

inline Eigen::Map<const Eigen::Vector3d> row(const double* p, int i) {
    return Eigen::Map<const Eigen::Vector3d>(p + 3 * i);
}

// Kabsch without a general SVD (the hot spot of every stage): with
// h = U S V^T, the eigenvectors of h^T h (closed form) are V, u_i =
// h v_i / s_i, and R = v1 u1^T + v2 u2^T + det(V) v3 (u1 x u2)^T,
// which also holds for a planar neighborhood (s3 = 0). h is the
// cross-covariance sum (reference offset) (current offset)^T; R maps
// reference offsets onto current ones. false: a collinear neighborhood.
bool kabsch_eigen(const Eigen::Matrix3d& h, Eigen::Matrix3d* rotation) {
    Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> eig;
    eig.computeDirect(h.transpose() * h);
    const Eigen::Matrix3d& v = eig.eigenvectors();  // ascending eigenvalues: v.col(2) is the largest
    const Eigen::Vector3d v1 = v.col(2), v2 = v.col(1), v3 = v1.cross(v2);
    const Eigen::Vector3d a1 = h * v1, a2 = h * v2;
    const double s1 = a1.norm(), s2 = a2.norm();
    if (!(s1 > 0.0) || !(s2 > 1e-9 * s1)) return false;  // collinear neighborhood
    const Eigen::Vector3d u1 = a1 / s1;
    const Eigen::Vector3d u2 = (a2 - u1.dot(a2) * u1).normalized();
    // v3 = v1 x v2, so det([v1 v2 v3]) = 1.
    *rotation = v1 * u1.transpose() + v2 * u2.transpose() + v3 * u1.cross(u2).transpose();
    return true;
}

// Horn's symmetric 4 x 4 matrix N of the cross-covariance h (row-major
// entries h[0..8]), for one fit (T = double) or several side by side.
template <class T>
[[gnu::always_inline]] inline void horn_matrix(const T (&h)[9], T (&n)[4][4]) {
    const T sxx = h[0], sxy = h[1], sxz = h[2], syx = h[3], syy = h[4], syz = h[5], szx = h[6], szy = h[7], szz = h[8];
    n[0][0] = sxx + syy + szz;
    n[0][1] = n[1][0] = syz - szy;
    n[0][2] = n[2][0] = szx - sxz;
    n[0][3] = n[3][0] = sxy - syx;
    n[1][1] = sxx - syy - szz;
    n[1][2] = n[2][1] = sxy + syx;
    n[1][3] = n[3][1] = szx + sxz;
    n[2][2] = -sxx + syy - szz;
    n[2][3] = n[3][2] = syz + szy;
    n[3][3] = -sxx - syy + szz;
}

// The determinant of a 4 x 4 matrix, by 2 x 2 minors of its two row pairs.
template <class T>
[[gnu::always_inline]] inline T det4(const T (&m)[4][4]) {
    const T a0 = m[0][0] * m[1][1] - m[0][1] * m[1][0], a1 = m[0][0] * m[1][2] - m[0][2] * m[1][0],
            a2 = m[0][0] * m[1][3] - m[0][3] * m[1][0], a3 = m[0][1] * m[1][2] - m[0][2] * m[1][1],
            a4 = m[0][1] * m[1][3] - m[0][3] * m[1][1], a5 = m[0][2] * m[1][3] - m[0][3] * m[1][2];
    const T b0 = m[2][0] * m[3][1] - m[2][1] * m[3][0], b1 = m[2][0] * m[3][2] - m[2][2] * m[3][0],
            b2 = m[2][0] * m[3][3] - m[2][3] * m[3][0], b3 = m[2][1] * m[3][2] - m[2][2] * m[3][1],
            b4 = m[2][1] * m[3][3] - m[2][3] * m[3][1], b5 = m[2][2] * m[3][3] - m[2][3] * m[3][2];
    return a0 * b5 - a1 * b4 + a2 * b3 + a3 * b2 - a4 * b1 + a5 * b0;
}

// Four doubles in one SIMD register (GCC's vector extension: AVX2 where the
// code is built for it, two SSE2 registers otherwise), and their masks.
typedef double V4 __attribute__((vector_size(32)));
using M4 = decltype(V4{} < V4{});
// The operations qcp_fast needs, for one double and for four.
inline double select(bool m, double a, double b) { return m ? a : b; }
inline bool finite(double x) { return std::isfinite(x); }
inline bool any(bool m) { return m; }
inline double sqrt_lanes(double x) { return std::sqrt(x); }
inline double abs_lanes(double x) { return std::abs(x); }
[[gnu::always_inline]] inline V4 select(M4 m, V4 a, V4 b) { return m ? a : b; }
[[gnu::always_inline]] inline M4 finite(V4 x) { return (x - x) == 0.0; }
[[gnu::always_inline]] inline bool any(M4 m) { return (m[0] | m[1] | m[2] | m[3]) != 0; }
[[gnu::always_inline]] inline V4 sqrt_lanes(V4 x) {
    return V4{std::sqrt(x[0]), std::sqrt(x[1]), std::sqrt(x[2]), std::sqrt(x[3])};
}
[[gnu::always_inline]] inline V4 abs_lanes(V4 x) { return x < 0.0 ? -x : x; }

// QCP's pieces, for one fit (T = double) or several side by side (T = V4),
// shared by kabsch_general and qcp_fast below so that both do the same
// arithmetic. The characteristic polynomial of Horn's N for the
// cross-covariance h (row-major): det(N - x I) = x^4 + c2 x^2 + c1 x + c0
// (N is traceless), with e1 = |h|^2 and e2 the sum of the principal 2 x 2
// minors of h^T h, which tell a degenerate set.
template <class T>
struct QcpPolynomial {
    T e1, e2, c0, c1, c2, n[4][4];
};
template <class T>
[[gnu::always_inline]] inline QcpPolynomial<T> qcp_polynomial(const T (&h)[9]) {
    QcpPolynomial<T> q;
    const T sxx = h[0], sxy = h[1], sxz = h[2], syx = h[3], syy = h[4], syz = h[5], szx = h[6], szy = h[7], szz = h[8];
    // b = h^T h; e1 in the order of Eigen's trace, which computed it first.
    const T b00 = sxx * sxx + syx * syx + szx * szx, b11 = sxy * sxy + syy * syy + szy * szy,
            b22 = sxz * sxz + syz * syz + szz * szz, b01 = sxx * sxy + syx * syy + szx * szy,
            b02 = sxx * sxz + syx * syz + szx * szz, b12 = sxy * sxz + syy * syz + szy * szz;
    q.e1 = b00 + (b11 + b22);
    q.e2 = b00 * b11 - b01 * b01 + b00 * b22 - b02 * b02 + b11 * b22 - b12 * b12;
    horn_matrix(h, q.n);
    q.c2 = -2.0 * q.e1;
    q.c1 = -8.0 * (sxx * (syy * szz - syz * szy) - sxy * (syx * szz - syz * szx) + sxz * (syx * szy - syy * szx));
    q.c0 = det4(q.n);
    return q;
}

// The largest root of the quartic by Newton's method, from
// min(sqrt(3 e1), bound) (bound 0: none), each lane of `active` until its
// own step is small. The largest eigenvalue s1 + s2 + sign(det h) s3 is at
// most sqrt(3 (s1^2 + s2^2 + s3^2)), and at most `bound` when the caller
// gives (sum |a|^2 + sum |b|^2) / 2, which is tight for a nearly rigid set;
// from above, Newton's steps on the quartic (all of whose roots are real)
// descend monotonically onto it. Newton converges quadratically: after a
// step below 1e-8 x, the error left is of the order of that step squared
// over the eigenvalue gap, far below what the rotation can resolve, so no
// step is spent only to confirm it.
template <class T, class M>
[[gnu::always_inline]] inline T qcp_root(const QcpPolynomial<T>& q, T bound, M active) {
    const T top = sqrt_lanes(3.0 * q.e1);
    T x = select((bound > 0.0) & (bound < top), bound, top);
    for (int it = 0; it < 60 && any(active); ++it) {
        const T x2 = x * x;
        const T p = (x2 + q.c2) * x2 + q.c1 * x + q.c0, dp = (4.0 * x2 + 2.0 * q.c2) * x + q.c1;
        const auto go = active & (dp > 0.0);
        const T step = p / dp;
        x = select(go, x - step, x);
        active = go & (abs_lanes(step) > 1e-8 * x);
    }
    return x;
}

// The rotation (row-major) of the unit quaternion (w, x, y, z) / sqrt(qq),
// with one division.
template <class T>
[[gnu::always_inline]] inline void quaternion_rotation(T w, T xq, T yq, T zq, T qq, T (&r)[9]) {
    const T s = 2.0 / qq;
    const T xx = s * xq * xq, yy = s * yq * yq, zz = s * zq * zq, xy = s * xq * yq, xz = s * xq * zq, yz = s * yq * zq,
            wx = s * w * xq, wy = s * w * yq, wz = s * w * zq;
    r[0] = 1.0 - (yy + zz), r[1] = xy - wz, r[2] = xz + wy;
    r[3] = xy + wz, r[4] = 1.0 - (xx + zz), r[5] = yz - wx;
    r[6] = xz - wy, r[7] = yz + wx, r[8] = 1.0 - (xx + yy);
}

// The same rotation by Horn's quaternion method with the characteristic
// polynomial of his 4 x 4 matrix N (Theobald 2005, "QCP"): the largest
// eigenvalue by Newton's method on the quartic from an upper bound, and the
// quaternion as a column of the adjugate of N - lambda I. No trigonometry and
// no iteration on matrices: several times faster than the eigen solve above,
// which still decides for nearly collinear neighborhoods (s2 / s1 below
// 1e-4), where the eigenvalue gap that this method needs is small.
bool kabsch_general(const Eigen::Matrix3d& h, Eigen::Matrix3d* rotation, double bound) {
    double hr[9];
    for (int k = 0; k < 9; ++k) hr[k] = h(k / 3, k % 3);
    const QcpPolynomial<double> poly = qcp_polynomial(hr);
    const double e1 = poly.e1, e2 = poly.e2, c1 = poly.c1, c2 = poly.c2;
    const auto& n = poly.n;
    if (!(e1 > 0.0) || !(e2 > 1e-8 * e1 * e1)) return kabsch_eigen(h, rotation);
    const double x = qcp_root(poly, bound, true);
    double m[4][4];
    for (int r = 0; r < 4; ++r)
        for (int c = 0; c < 4; ++c) m[r][c] = n[r][c] - (r == c ? x : 0.0);
    // adj(N - x I) = c q q^T: its largest diagonal entry picks the column.
    auto cofactor = [&](int r, int c) {
        int rows[3], cols[3];
        for (int k = 0, a = 0, d = 0; k < 4; ++k) {
            if (k != r) rows[a++] = k;
            if (k != c) cols[d++] = k;
        }
        const double det =
                m[rows[0]][cols[0]] *
                        (m[rows[1]][cols[1]] * m[rows[2]][cols[2]] - m[rows[1]][cols[2]] * m[rows[2]][cols[1]]) -
                m[rows[0]][cols[1]] *
                        (m[rows[1]][cols[0]] * m[rows[2]][cols[2]] - m[rows[1]][cols[2]] * m[rows[2]][cols[0]]) +
                m[rows[0]][cols[2]] *
                        (m[rows[1]][cols[0]] * m[rows[2]][cols[1]] - m[rows[1]][cols[1]] * m[rows[2]][cols[0]]);
        return (r + c) % 2 ? -det : det;
    };
    // adj = prod (x_k - x) q q^T over the other three eigenvalues: next to
    // nothing when the largest is (nearly) double, where the rotation is
    // not well defined and the eigen solve decides. Its trace is -p'(x), so
    // its first diagonal entry tells q_0^2 without the other three: for a
    // rotation of up to 120 degrees (q_0^2 >= 1/4), the first column is the
    // quaternion, well conditioned; otherwise the column with the largest
    // diagonal entry is.
    double q[4];
    const double tiny = 1e-12 * x * x * x;
    const double d0 = cofactor(0, 0), trace_adj = -((4.0 * x * x + 2.0 * c2) * x + c1);
    if (std::abs(d0) > tiny && std::abs(d0) >= 0.25 * std::abs(trace_adj)) {
        q[0] = d0;
        for (int k = 1; k < 4; ++k) q[k] = cofactor(0, k);
    } else {
        int best = 0;
        double diag[4], top = -1.0;
        for (int k = 0; k < 4; ++k) {
            diag[k] = k == 0 ? d0 : cofactor(k, k);
            if (std::abs(diag[k]) > top) top = std::abs(diag[k]), best = k;
        }
        if (!(top > tiny)) return kabsch_eigen(h, rotation);
        for (int k = 0; k < 4; ++k) q[k] = k == best ? diag[k] : cofactor(best, k);
    }
    const double qq = q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3];
    if (!(qq > 0.0) || !std::isfinite(qq)) return kabsch_eigen(h, rotation);
    double r[9];
    quaternion_rotation(q[0], q[1], q[2], q[3], qq, r);
    for (int k = 0; k < 9; ++k) (*rotation)(k / 3, k % 3) = r[k];
    return true;
}

// kabsch_general's common case, for one cross-covariance (T = double) or
// four side by side (T = V4): h[k] is entry k (row-major) of h, bound its
// bound (0: none). Where the returned mask is set, r[k] is the rotation, the
// same bit for bit as kabsch_general's; elsewhere (a degenerate set, a
// rotation beyond 120 degrees, or no usable column) kabsch_general decides.
// The polynomial, its root and the rotation are kabsch_general's own pieces,
// and row 0 of the adjugate is its cofactor formula: the same operations in
// the same order, with no FMA contraction (the build targets no FMA).
template <class T>
[[gnu::always_inline]] inline auto qcp_fast(const T (&h)[9], T bound, T (&r)[9]) {
    const QcpPolynomial<T> poly = qcp_polynomial(h);
    auto fast = (poly.e1 > 0.0) & (poly.e2 > 1e-8 * poly.e1 * poly.e1);
    const T x = qcp_root(poly, bound, fast);
    T m[4][4];
    for (int i = 0; i < 4; ++i)
        for (int j = 0; j < 4; ++j) m[i][j] = i == j ? poly.n[i][j] - x : poly.n[i][j] - 0.0;
    // Row 0 of the adjugate, by kabsch_general's cofactor formula (columns
    // u < v < w: those other than the entry's).
    auto cofactor0 = [&](int u, int v, int w, bool odd) {
        const T det = m[1][u] * (m[2][v] * m[3][w] - m[2][w] * m[3][v]) -
                      m[1][v] * (m[2][u] * m[3][w] - m[2][w] * m[3][u]) +
                      m[1][w] * (m[2][u] * m[3][v] - m[2][v] * m[3][u]);
        return odd ? -det : det;
    };
    const T tiny = 1e-12 * x * x * x;
    const T d0 = cofactor0(1, 2, 3, false), trace_adj = -((4.0 * x * x + 2.0 * poly.c2) * x + poly.c1);
    const T q0 = d0, q1 = cofactor0(0, 2, 3, true), q2 = cofactor0(0, 1, 3, false), q3 = cofactor0(0, 1, 2, true);
    const T qq = q0 * q0 + q1 * q1 + q2 * q2 + q3 * q3;
    fast = fast & (abs_lanes(d0) > tiny) & (abs_lanes(d0) >= 0.25 * abs_lanes(trace_adj)) & (qq > 0.0) & finite(qq);
    quaternion_rotation(q0, q1, q2, q3, qq, r);
    return fast;
}

// The rotation that best maps reference offsets onto current ones, from
// their cross-covariance h (see kabsch_general), from `bound` when given.
bool kabsch(const Eigen::Matrix3d& h, Eigen::Matrix3d* rotation, double bound = 0.0) {
    count_rotation_fits(1);
    double hl[9], rl[9];
    for (int k = 0; k < 9; ++k) hl[k] = h(k / 3, k % 3);
    if (!qcp_fast<double>(hl, bound, rl)) return kabsch_general(h, rotation, bound);
    for (int k = 0; k < 9; ++k) (*rotation)(k / 3, k % 3) = rl[k];
    return true;
}

// The sums of one neighborhood's fit, neighbor by neighbor: the
// cross-covariance h = sum a b^T of the reference offsets a and current
// offsets b from the centre, their sums, and their squared norms.
struct FitSums {
    Eigen::Matrix3d h = Eigen::Matrix3d::Zero();
    double sa[3] = {0.0, 0.0, 0.0}, sb[3] = {0.0, 0.0, 0.0}, aa = 0.0, bb = 0.0;
    int used = 0;

    void add(const double* a, const double* b) {
        for (int c = 0; c < 3; ++c)
            for (int r = 0; r < 3; ++r) h(r, c) += a[r] * b[c];
        for (int c = 0; c < 3; ++c) sa[c] += a[c], sb[c] += b[c];
        aa += a[0] * a[0] + a[1] * a[1] + a[2] * a[2];
        bb += b[0] * b[0] + b[1] * b[1] + b[2] * b[2];
        ++used;
    }
    // The fit of at least two neighbors, from the bound that suits QCP.
    bool fit(Eigen::Matrix3d* r) const { return used >= 2 && kabsch(h, r, 0.5 * (aa + bb)); }
};

// The rotation fits of four cross-covariances side by side (h row-major,
// lane l: fit l) for the lanes of `valid`, the same bit for bit as
// kabsch's: QCP's common case in the lanes, kabsch_general lane by lane
// elsewhere; lanes whose fit fails leave `valid`.
[[gnu::always_inline]] inline void fit4(const V4 (&h)[9], V4 bound, V4 (&r)[9], M4& valid) {
#ifdef FACECAP_COUNT_FITS
    for (int l = 0; l < 4; ++l) count_rotation_fits(valid[l] != 0);
#endif
    const M4 fast = qcp_fast<V4>(h, bound, r);
    for (int l = 0; l < 4; ++l) {
        if (!valid[l] || fast[l]) continue;
        Eigen::Matrix3d hl, rl;
        for (int e = 0; e < 9; ++e) hl(e / 3, e % 3) = h[e][l];
        if (kabsch_general(hl, &rl, bound[l]))
            for (int e = 0; e < 9; ++e) r[e][l] = rl(e / 3, e % 3);
        else
            valid[l] = 0;
    }
}

}  // namespace

namespace detail {

__attribute__((target_clones("avx2", "default"))) void fit_rotations(std::size_t n, const Eigen::Matrix3d* h,
                                                                     const double* bound, Eigen::Matrix3d* r,
                                                                     std::uint8_t* ok) {
    constexpr int kLanes = 4;
    for (std::size_t k0 = 0; k0 < n; k0 += kLanes) {
        const int lanes = static_cast<int>(std::min<std::size_t>(kLanes, n - k0));
        V4 hl[9], bl, rl[9];
        M4 valid;
        for (int l = 0; l < kLanes; ++l) {
            // A short last batch repeats its last fit in the lanes left over.
            const std::size_t k = k0 + static_cast<std::size_t>(std::min(l, lanes - 1));
            for (int e = 0; e < 9; ++e) hl[e][l] = h[k](e / 3, e % 3);
            bl[l] = bound[k];
            valid[l] = l < lanes ? -1 : 0;
        }
        fit4(hl, bl, rl, valid);
        for (int l = 0; l < lanes; ++l) {
            const std::size_t k = k0 + static_cast<std::size_t>(l);
            for (int e = 0; e < 9; ++e) r[k](e / 3, e % 3) = rl[e][l];
            ok[k] = valid[l] != 0;
        }
    }
}

}  // namespace detail

namespace {

// A buffer of at least n Ts, kept from call to call.
template <class T>
struct Scratch {
    std::unique_ptr<T[]> p;
    std::size_t size = 0;
    T* get(std::size_t n) {
        if (n > size) p.reset(new T[n]), size = n;
        return p.get();
    }
};

// The neighborhoods' flat arrays of a LocalPredictor (see its members).
struct FlatMesh {
    std::size_t m;
    const int *first, *flat;
    const double* offsets;
};

// Neighborhood j's sums of `positions` (one frame), with each neighbor's
// current offset from j into cur and whether it is there into present (at
// first[j] + t). False, and nothing gathered, when j is missing or none of
// its neighbors is wanted.
bool gather_sums(const FlatMesh& g, std::size_t j, const double* positions, const std::uint8_t* want, double* cur,
                 std::uint8_t* present, FitSums* out) {
    const double* pj = positions + 3 * j;
    if (!detail::finite3(pj)) return false;
    const int* nb = g.flat + g.first[j];
    const double* ref = g.offsets + 3 * static_cast<std::size_t>(g.first[j]);
    const int deg = g.first[j + 1] - g.first[j];
    bool needed = false;
    for (int t = 0; t < deg && !needed; ++t) needed = !want || want[nb[t]];
    if (!needed) return false;
    // Summed in a local, kept in registers (sums in memory could alias cur,
    // and each += would go through memory), then stored.
    FitSums fs;
    for (int t = 0; t < deg; ++t) {
        const double* pq = positions + 3 * nb[t];
        std::uint8_t& here = present[static_cast<std::size_t>(g.first[j] + t)];
        here = detail::finite3(pq);
        if (!here) continue;
        double* b = cur + 3 * static_cast<std::size_t>(g.first[j] + t);
        for (int c = 0; c < 3; ++c) b[c] = pq[c] - pj[c];
        fs.add(ref + 3 * t, b);
    }
    *out = fs;
    return true;
}

// Neighborhood j's sums of `positions` (one frame) over its present
// neighbors other than a and b: the fit of j without them (j itself
// present; the caller checks).
FitSums sums_without(const FlatMesh& g, std::size_t j, const double* positions, int a, int b) {
    const double* pj = positions + 3 * j;
    const int* nb = g.flat + g.first[j];
    const double* ref = g.offsets + 3 * static_cast<std::size_t>(g.first[j]);
    const int deg = g.first[j + 1] - g.first[j];
    FitSums fs;
    for (int t = 0; t < deg; ++t) {
        const int k = nb[t];
        const double* pk = positions + 3 * k;
        if (k == a || k == b || !detail::finite3(pk)) continue;
        const double d[3] = {pk[0] - pj[0], pk[1] - pj[1], pk[2] - pj[2]};
        fs.add(ref + 3 * t, d);
    }
    return fs;
}

// A neighborhood's sums for four frames side by side (lane l: frame l), as
// FitSums gathers them, with j's position and, per neighbor t (entry
// first[j] + t), the current offset from j and whether it is there (at t of
// the caller's arrays).
struct Sums4 {
    V4 h[9], sa[3], sb[3], aa, bb, used, pj[3];
    M4 active;  // j present, and some neighbor wanted
};

// The lanes of entry `at` of the four frames.
[[gnu::always_inline]] inline V4 lanes_of(const double* const (&positions)[4], std::size_t at) {
    V4 v;
    for (int l = 0; l < 4; ++l) v[l] = positions[l][at];
    return v;
}
[[gnu::always_inline]] inline M4 wanted4(const std::uint8_t* const (&want)[4], int i) {
    M4 w;
    for (int l = 0; l < 4; ++l) w[l] = !want[l] || want[l][i] ? -1 : 0;
    return w;
}

// Each lane does the scalar loop's IEEE operations in its order (a sample a
// lane lacks leaves the sums as they were, by selection rather than by
// adding zero), so the results are the scalar loop's bit for bit.
[[gnu::always_inline]] inline void gather_sums4(const FlatMesh& g, std::size_t j, const double* const (&positions)[4],
                                                const std::uint8_t* const (&want)[4], Sums4& fs, V4* cur, M4* present) {
    const M4 none{0, 0, 0, 0};
    for (int c = 0; c < 3; ++c) fs.pj[c] = lanes_of(positions, 3 * j + static_cast<std::size_t>(c));
    const M4 pj_here = finite(fs.pj[0]) & finite(fs.pj[1]) & finite(fs.pj[2]);
    const int f0 = g.first[j], deg = g.first[j + 1] - f0;
    M4 needed = none;
    for (int t = 0; t < deg; ++t) needed |= wanted4(want, g.flat[f0 + t]);
    fs.active = pj_here & needed;
    if (!any(fs.active)) return;
    V4 h[9] = {}, sa[3] = {}, sb[3] = {}, aa = {}, bb = {}, used = {};
    for (int t = 0; t < deg; ++t) {
        const std::size_t at = static_cast<std::size_t>(f0 + t), ut = static_cast<std::size_t>(t);
        const std::size_t q = 3 * static_cast<std::size_t>(g.flat[at]);
        V4 b[3];
        for (int c = 0; c < 3; ++c) b[c] = lanes_of(positions, q + static_cast<std::size_t>(c)) - fs.pj[c];
        const M4 here = finite(lanes_of(positions, q)) & finite(lanes_of(positions, q + 1)) &
                        finite(lanes_of(positions, q + 2));
        present[ut] = here;
        for (int c = 0; c < 3; ++c) cur[3 * ut + static_cast<std::size_t>(c)] = b[c];
        const double* a = g.offsets + 3 * at;
        for (int c = 0; c < 3; ++c)
            for (int r = 0; r < 3; ++r) h[3 * r + c] = select(here, h[3 * r + c] + a[r] * b[c], h[3 * r + c]);
        for (int c = 0; c < 3; ++c)
            sa[c] = select(here, sa[c] + a[c], sa[c]), sb[c] = select(here, sb[c] + b[c], sb[c]);
        aa = select(here, aa + (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]), aa);
        bb = select(here, bb + (b[0] * b[0] + b[1] * b[1] + b[2] * b[2]), bb);
        used = select(here, used + 1.0, used);
    }
    for (int e = 0; e < 9; ++e) fs.h[e] = h[e];
    for (int c = 0; c < 3; ++c) fs.sa[c] = sa[c], fs.sb[c] = sb[c];
    fs.aa = aa, fs.bb = bb, fs.used = used;
}

// The estimate of the target at entry `at` of j's neighborhood from the fit
// r: the centroids of j and its neighbors other than the target
// (n of them besides j), each lane as the scalar loops compute it.
struct Estimate4 {
    V4 est[3], ca[3], cb[3], n, inv;
};
[[gnu::always_inline]] inline Estimate4 estimate4(const Sums4& fs, const double* a, const V4* b, M4 here,
                                                  const V4 (&r)[9]) {
    Estimate4 e;
    e.n = select(here, fs.used - 1.0, fs.used);
    e.inv = 1.0 / (e.n + 1.0);
    V4 v[3];
    for (int c = 0; c < 3; ++c) {
        e.ca[c] = select(here, fs.sa[c] - a[c], fs.sa[c]) * e.inv;
        e.cb[c] = select(here, fs.sb[c] - b[c], fs.sb[c]) * e.inv;
        v[c] = a[c] - e.ca[c];
    }
    for (int c = 0; c < 3; ++c)
        e.est[c] = fs.pj[c] + e.cb[c] + (r[3 * c] * v[0] + r[3 * c + 1] * v[1] + r[3 * c + 2] * v[2]);
    return e;
}

// Per marker i, the sums of the estimates of i by the neighborhoods it
// belongs to (lane l: frame l). The four-frame loops below visit the
// neighborhoods in ascending j, and add each estimate of a neighborhood's
// markers as they go: for each i, in ascending j, the order of the scalar
// loops (the reverse index of the entries, LocalPredictor's into_*).
struct Acc4 {
    V4 sum[3], wsum, count;

    // The estimate est with weight w, in the lanes of `use`.
    [[gnu::always_inline]] void add(M4 use, const V4 (&est)[3], V4 w) {
        for (int c = 0; c < 3; ++c) sum[c] = select(use, sum[c] + w * est[c], sum[c]);
        wsum = select(use, wsum + w, wsum);
        count = select(use, count + 1.0, count);
    }
};

// The outputs of the lanes that want each marker, from its sums.
[[gnu::always_inline]] inline void put_all4(const FlatMesh& g, const Acc4* acc, const std::uint8_t* const (&want)[4],
                                            double* const (&out)[4], int* const (&counts)[4]) {
    for (std::size_t i = 0; i < g.m; ++i)
        for (int l = 0; l < 4; ++l) {
            if (want[l] && !want[l][i]) continue;
            counts[l][i] += static_cast<int>(acc[i].count[l]);
            if (counts[l][i] > 0)
                for (std::size_t c = 0; c < 3; ++c) out[l][3 * i + c] = acc[i].sum[c][l] / acc[i].wsum[l];
        }
}

// Buffers per thread for the four-frame loops below: per neighbor entry of
// one neighborhood at a time, the current offsets and their presence; per
// marker, the sums of its estimates.
struct Frames4 {
    Scratch<V4> cur_buf;
    Scratch<M4> present_buf;
    Scratch<Acc4> acc_buf, acc_in_buf;

    // The buffers of one call, held by the caller in a local (not reloaded
    // from thread-local storage at every access).
    struct View {
        V4* cur;  // neighbor t of the neighborhood at hand: [3 t, + 3)
        M4* present;
        Acc4* acc;
        Acc4* acc_in;  // a second set of sums, where `both` asked for it (null otherwise)
    };
    // Sized for g's largest neighborhood and its markers, the sums cleared.
    View start(const FlatMesh& g, bool both = false) {
        std::size_t most = 0;
        for (std::size_t j = 0; j < g.m; ++j)
            most = std::max<std::size_t>(most, static_cast<std::size_t>(g.first[j + 1] - g.first[j]));
        const View v{cur_buf.get(3 * most), present_buf.get(most), acc_buf.get(g.m),
                     both ? acc_in_buf.get(g.m) : nullptr};
        for (std::size_t i = 0; i < g.m; ++i) v.acc[i] = Acc4{};
        if (both)
            for (std::size_t i = 0; i < g.m; ++i) v.acc_in[i] = Acc4{};
        return v;
    }
};

// The estimates of neighborhood j's markers with the target in its frame
// (one fit of all of them, only the centroids without the target), from
// its sums fs, added to acc: predict_frames4's work for one neighborhood.
[[gnu::always_inline]] inline void add_in_frames4(const FlatMesh& g, std::size_t j, const Sums4& fs, const V4* cur,
                                                  const M4* present, const std::uint8_t* const (&want)[4], Acc4* acc) {
    if (!any(fs.active)) return;  // (then the sums were not gathered)
    M4 valid = fs.active & (fs.used >= 2.0);
    if (!any(valid)) return;
    V4 r[9];
    fit4(fs.h, 0.5 * (fs.aa + fs.bb), r, valid);
    for (int t = 0; t < g.first[j + 1] - g.first[j]; ++t) {
        const std::size_t e = static_cast<std::size_t>(g.first[j] + t), i = static_cast<std::size_t>(g.flat[e]);
        const M4 here = present[t];
        const M4 use = valid & wanted4(want, static_cast<int>(i)) & (select(here, fs.used - 1.0, fs.used) >= 2.0);
        if (!any(use)) continue;
        const Estimate4 est = estimate4(fs, g.offsets + 3 * e, cur + 3 * t, here, r);
        acc[i].add(use, est.est, V4{1.0, 1.0, 1.0, 1.0});
    }
}

// predict_all with the target in the frames and uniform weights, for four
// frames side by side: lane l of every vector is frame l.
__attribute__((target_clones("avx2", "default"))) void predict_frames4(const FlatMesh& g,
                                                                       const double* const (&positions)[4],
                                                                       double* const (&out)[4], int* const (&counts)[4],
                                                                       const std::uint8_t* const (&want)[4]) {
    thread_local Frames4 frames;
    const Frames4::View buf = frames.start(g);
    for (std::size_t j = 0; j < g.m; ++j) {
        Sums4 fs;
        gather_sums4(g, j, positions, want, fs, buf.cur, buf.present);
        add_in_frames4(g, j, fs, buf.cur, buf.present, want, buf.acc);
    }
    put_all4(g, buf.acc, want, out, counts);
}

// predict_all leaving the target out of the fits, for four frames side by
// side: per entry (j, t), the fit of j's neighbors other than t (all of
// them in the lanes that lack t), with uniform or residual weights.
// With out_in (and counts_in), also predict_frames4's estimates, with the
// target in the frames and uniform weights, from the same sums: per
// neighborhood the fit predict_frames4 makes, and its estimates added to
// a second set of sums, in the same order (ascending j) and bit for bit.
__attribute__((target_clones("avx2", "default"))) void predict_frames4_leave_out(
        const FlatMesh& g, const double* const (&positions)[4], double* const (&out)[4], int* const (&counts)[4],
        const std::uint8_t* const (&want)[4], bool weighted, double floor2, double* const* out_in = nullptr,
        int* const* counts_in = nullptr) {
    thread_local Frames4 frames;
    const bool both = out_in != nullptr;
    const Frames4::View buf = frames.start(g, both);
    for (std::size_t j = 0; j < g.m; ++j) {
        Sums4 fs;
        gather_sums4(g, j, positions, want, fs, buf.cur, buf.present);
        // (The sums and presence of a neighborhood no lane needs are not gathered.)
        if (!any(fs.active)) continue;
        if (both) add_in_frames4(g, j, fs, buf.cur, buf.present, want, buf.acc_in);
        for (int t = 0; t < g.first[j + 1] - g.first[j]; ++t) {
            const std::size_t e = static_cast<std::size_t>(g.first[j] + t), i = static_cast<std::size_t>(g.flat[e]);
            const M4 here = buf.present[t];
            M4 use = fs.active & wanted4(want, g.flat[e]) & (select(here, fs.used - 1.0, fs.used) >= 2.0);
            if (!any(use)) continue;
            const double* a = g.offsets + 3 * e;
            const V4* b = buf.cur + 3 * t;
            V4 h[9];
            for (int c = 0; c < 3; ++c)
                for (int q = 0; q < 3; ++q) h[3 * q + c] = select(here, fs.h[3 * q + c] - a[q] * b[c], fs.h[3 * q + c]);
            const V4 bound = select(here,
                                    0.5 * ((fs.aa - (a[0] * a[0] + a[1] * a[1] + a[2] * a[2])) +
                                           (fs.bb - (b[0] * b[0] + b[1] * b[1] + b[2] * b[2]))),
                                    0.5 * (fs.aa + fs.bb));
            V4 r[9];
            fit4(h, bound, r, use);
            if (!any(use)) continue;
            const Estimate4 est = estimate4(fs, a, b, here, r);
            V4 w = {1.0, 1.0, 1.0, 1.0};
            if (weighted) {
                // Mean squared residual of the fit about the centroids, from
                // the moments, as the scalar loop computes it (trace(hi r) in
                // Eigen's order, lane by lane).
                V4 trace_hr;
                for (int l = 0; l < 4; ++l) {
                    Eigen::Matrix3d hl, rl;
                    for (int k = 0; k < 9; ++k) hl(k / 3, k % 3) = h[k][l], rl(k / 3, k % 3) = r[k][l];
                    trace_hr[l] = hl.cwiseProduct(rl.transpose()).sum();
                }
                const V4 aai = select(here, fs.aa - (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]), fs.aa);
                const V4 bbi = select(here, fs.bb - (b[0] * b[0] + b[1] * b[1] + b[2] * b[2]), fs.bb);
                V4 e2 = {};
                for (int c = 0; c < 3; ++c) {
                    const V4 d =
                            est.cb[c] - (r[3 * c] * est.ca[0] + r[3 * c + 1] * est.ca[1] + r[3 * c + 2] * est.ca[2]);
                    e2 = c == 0 ? d * d : e2 + d * d;
                }
                const V4 ss = bbi + aai - 2.0 * trace_hr - (est.n + 1.0) * e2;
                // std::max(ss, 0.0), NaN included.
                w = 1.0 / (floor2 + select(ss < 0.0, V4{0.0, 0.0, 0.0, 0.0}, ss) * est.inv);
            }
            buf.acc[i].add(use, est.est, w);
        }
    }
    put_all4(g, buf.acc, want, out, counts);
    if (both) {
        double* const o[4] = {out_in[0], out_in[1], out_in[2], out_in[3]};
        int* const c[4] = {counts_in[0], counts_in[1], counts_in[2], counts_in[3]};
        put_all4(g, buf.acc_in, want, o, c);
    }
}

}  // namespace

void LocalPredictor::predict_all(std::size_t n, const double* const* positions, double* const* out, int* const* counts,
                                 const std::uint8_t* const* want, bool target_in_frames) const {
    predict_lanes(n, positions, out, counts, want, target_in_frames, nullptr, nullptr);
}

void LocalPredictor::predict_all_both(std::size_t n, const double* const* positions, double* const* out,
                                      int* const* counts, double* const* out_in, int* const* counts_in,
                                      const std::uint8_t* const* want) const {
    if (method_ != FrameMethod::kFit || weighting_ != NeighborWeighting::kUniform || n < 2) {
        predict_all(n, positions, out, counts, want, false);
        predict_all(n, positions, out_in, counts_in, want, true);
        return;
    }
    predict_lanes(n, positions, out, counts, want, false, out_in, counts_in);
}

void LocalPredictor::predict_lanes(std::size_t n, const double* const* positions, double* const* out,
                                   int* const* counts, const std::uint8_t* const* want, bool target_in_frames,
                                   double* const* out_in, int* const* counts_in) const {
    if (n > 4) throw std::invalid_argument("predict_all: at most 4 frames at once");
    const bool weighted = weighting_ == NeighborWeighting::kResidual;
    if (method_ != FrameMethod::kFit || (target_in_frames && weighted) || n < 2) {
        for (std::size_t k = 0; k < n; ++k) predict_all(positions[k], out[k], counts[k], want[k], target_in_frames);
        return;
    }
    const std::size_t m = mesh_->num_markers();
    const bool both = out_in != nullptr;
    for (std::size_t k = 0; k < n; ++k) {
        std::fill(out[k], out[k] + 3 * m, kNaN);
        std::fill(counts[k], counts[k] + m, 0);
        if (!both) continue;
        std::fill(out_in[k], out_in[k] + 3 * m, kNaN);
        std::fill(counts_in[k], counts_in[k] + m, 0);
    }
    // Lanes without a frame repeat the first one, into scratch outputs
    // (two sets of them, for out_in).
    struct Spare {
        std::vector<double> out;
        std::vector<int> counts;
    };
    thread_local Spare tls;
    Spare& spare = tls;  // (one lookup of the thread's storage)
    std::vector<double>& spare_out = spare.out;
    std::vector<int>& spare_counts = spare.counts;
    spare_out.resize(2 * 3 * m * 4);
    spare_counts.assign(2 * m * 4, 0);
    const double* p4[4];
    double *o4[4], *oi4[4];
    int *c4[4], *ci4[4];
    const std::uint8_t* w4[4];
    for (std::size_t l = 0; l < 4; ++l) {
        const bool real = l < n;
        p4[l] = positions[real ? l : 0];
        o4[l] = real ? out[l] : spare_out.data() + 3 * m * l;
        c4[l] = real ? counts[l] : spare_counts.data() + m * l;
        oi4[l] = both && real ? out_in[l] : spare_out.data() + 3 * m * (4 + l);
        ci4[l] = both && real ? counts_in[l] : spare_counts.data() + m * (4 + l);
        w4[l] = want[real ? l : 0];
    }
    const FlatMesh g{m, first_.data(), flat_.data(), offsets_.data()};
    if (target_in_frames)
        predict_frames4(g, p4, o4, c4, w4);
    else
        predict_frames4_leave_out(g, p4, o4, c4, w4, weighted, floor2_, both ? oi4 : nullptr, both ? ci4 : nullptr);
}

bool fit_rotation(const Eigen::Matrix3d& h, Eigen::Matrix3d* rotation) { return kabsch(h, rotation); }

namespace {

constexpr detail::EnumName<FrameMethod> kFrameMethodNames[] = {{FrameMethod::kFit, "fit"},
                                                               {FrameMethod::kLipman, "lipman"}};
constexpr detail::EnumName<NeighborWeighting> kWeightingNames[] = {{NeighborWeighting::kUniform, "uniform"},
                                                                   {NeighborWeighting::kResidual, "residual"}};

}  // namespace

FrameMethod parse_frame_method(const std::string& name) {
    return detail::parse_enum(kFrameMethodNames, name, "frame method");
}

std::string to_string(FrameMethod method) { return detail::enum_name(kFrameMethodNames, method); }

const std::vector<std::string>& frame_method_names() { return detail::enum_names_of<kFrameMethodNames>(); }

NeighborWeighting parse_weighting(const std::string& name) {
    return detail::parse_enum(kWeightingNames, name, "neighbor weighting");
}

std::string to_string(NeighborWeighting weighting) { return detail::enum_name(kWeightingNames, weighting); }

const std::vector<std::string>& weighting_names() { return detail::enum_names_of<kWeightingNames>(); }

void detail::gather_frame(const Take& take, const std::vector<int>& columns, std::size_t f, double* out) {
    const double* src = take.positions_data() + f * take.num_markers() * 3;
    for (std::size_t i = 0; i < columns.size(); ++i)
        for (int c = 0; c < 3; ++c) out[i * 3 + c] = src[columns[i] * 3 + c];
}

void detail::gather_frame(const Take& take, const std::vector<int>& columns, std::size_t f, std::vector<double>& out) {
    out.resize(columns.size() * 3);
    detail::gather_frame(take, columns, f, out.data());
}

LocalPredictor::LocalPredictor(const MarkerMesh& mesh, FrameMethod method, NeighborWeighting weighting,
                               double residual_floor)
    : mesh_(&mesh),
      method_(method),
      weighting_(method == FrameMethod::kFit ? weighting : NeighborWeighting::kUniform),
      floor2_(std::pow(residual_floor * mesh.mean_edge_length(), 2)) {
    const RowMatrixX3d& ref = mesh.reference();
    first_.assign(1, 0);
    for (std::size_t j = 0; j < mesh.num_markers(); ++j) {
        for (int k : mesh.neighbors(j)) {
            flat_.push_back(k);
            for (int c = 0; c < 3; ++c) offsets_.push_back(ref(k, c) - ref(static_cast<Eigen::Index>(j), c));
        }
        first_.push_back(static_cast<int>(flat_.size()));
    }
    // The same entries by the marker they name (a counting sort: j stays ascending).
    const std::size_t m = mesh.num_markers();
    into_first_.assign(m + 1, 0);
    for (const int k : flat_) ++into_first_[static_cast<std::size_t>(k) + 1];
    for (std::size_t i = 0; i < m; ++i) into_first_[i + 1] += into_first_[i];
    into_flat_.resize(flat_.size());
    into_j_.resize(flat_.size());
    std::vector<int> next(into_first_.begin(), into_first_.end() - 1);
    for (std::size_t j = 0; j < m; ++j)
        for (int at = first_[j]; at < first_[j + 1]; ++at) {
            const int slot = next[static_cast<std::size_t>(flat_[static_cast<std::size_t>(at)])]++;
            into_flat_[static_cast<std::size_t>(slot)] = at;
            into_j_[static_cast<std::size_t>(slot)] = static_cast<int>(j);
        }
}

int LocalPredictor::present_neighbors(int i, const double* positions) const {
    int n = 0;
    for (int k : mesh_->neighbors(i)) n += detail::finite3(positions + 3 * k);
    return n;
}

bool LocalPredictor::lipman_frame(int j, const std::vector<int>& subset, const double* positions, bool reference,
                                  Eigen::Matrix3d* frame) const {
    const RowMatrixX3d& ref = mesh_->reference();
    auto p = [&](int k) -> Eigen::Vector3d {
        return reference ? Eigen::Vector3d(ref.row(k).transpose()) : Eigen::Vector3d(row(positions, k));
    };
    const Eigen::Vector3d pj = p(j);
    // Mean normal of the triangles around j whose corners are all in the subset.
    Eigen::Vector3d n = Eigen::Vector3d::Zero();
    auto in_subset = [&](int k) {
        for (int s : subset)
            if (s == k) return true;
        return false;
    };
    for (int t : mesh_->incident_triangles(j)) {
        const auto tri = mesh_->triangles().row(t);
        int a = -1, b = -1;
        for (int c = 0; c < 3; ++c)
            if (tri(c) == j) a = tri((c + 1) % 3), b = tri((c + 2) % 3);
        if (a < 0 || !in_subset(a) || !in_subset(b)) continue;
        n += ((p(a) - pj).cross(p(b) - pj)).normalized();
    }
    if (n.squaredNorm() < 1e-24) n = (p(subset[0]) - pj).cross(p(subset[1]) - pj);
    const double nn = n.norm();
    if (!(nn > 1e-12)) return false;
    n /= nn;
    Eigen::Vector3d b = p(subset[0]) - pj;
    b -= b.dot(n) * n;
    const double bn = b.norm();
    if (!(bn > 1e-12)) return false;
    b /= bn;
    frame->col(0) = b;
    frame->col(1) = n.cross(b);
    frame->col(2) = n;
    return true;
}

bool LocalPredictor::relative_rotation(int j, const double* positions, Eigen::Matrix3d* rotation, int exclude_a,
                                       int exclude_b) const {
    if (!detail::finite3(positions + 3 * j)) return false;
    const std::vector<int>& nbrs = mesh_->neighbors(j);
    if (method_ == FrameMethod::kFit) {
        // The sums and the fit of predict's (predict_fits): the same rotation bit for bit.
        const FlatMesh g{mesh_->num_markers(), first_.data(), flat_.data(), offsets_.data()};
        return sums_without(g, static_cast<std::size_t>(j), positions, exclude_a, exclude_b).fit(rotation);
    }
    std::vector<int> subset;
    subset.reserve(nbrs.size());
    for (int k : nbrs)
        if (k != exclude_a && k != exclude_b && detail::finite3(positions + 3 * k)) subset.push_back(k);
    if (subset.size() < 2) return false;
    Eigen::Matrix3d cur, refr;
    if (!lipman_frame(j, subset, positions, false, &cur) || !lipman_frame(j, subset, positions, true, &refr))
        return false;
    *rotation = cur * refr.transpose();
    return true;
}

bool LocalPredictor::predict_from(int j, int i, const double* positions, Eigen::Vector3d* out, int exclude,
                                  double* residual) const {
    Eigen::Matrix3d r;
    if (!relative_rotation(j, positions, &r, i, exclude)) return false;
    const RowMatrixX3d& ref = mesh_->reference();
    if (method_ == FrameMethod::kLipman) {
        *out = row(positions, j) + r * (ref.row(i) - ref.row(j)).transpose();
        if (residual) *residual = 0.0;
        return true;
    }
    Eigen::Vector3d cp = row(positions, j), cq = ref.row(j).transpose();
    int n = 1;
    for (int k : mesh_->neighbors(j))
        if (k != i && k != exclude && detail::finite3(positions + 3 * k)) {
            cp += row(positions, k);
            cq += ref.row(k).transpose();
            ++n;
        }
    cp /= n;
    cq /= n;
    *out = cp + r * (ref.row(i).transpose() - cq);
    if (residual) {
        double sum = (row(positions, j) - cp - r * (ref.row(j).transpose() - cq)).squaredNorm();
        for (int k : mesh_->neighbors(j))
            if (k != i && k != exclude && detail::finite3(positions + 3 * k))
                sum += (row(positions, k) - cp - r * (ref.row(k).transpose() - cq)).squaredNorm();
        *residual = sum / n;
    }
    return true;
}

int LocalPredictor::predict(int i, const double* positions, Eigen::Vector3d* out, int exclude) const {
    if (method_ == FrameMethod::kFit) return predict_fit(i, positions, out, exclude);
    Eigen::Vector3d sum = Eigen::Vector3d::Zero(), one;
    double wsum = 0.0, res = 0.0;
    const bool weighted = weighting_ == NeighborWeighting::kResidual;
    int n = 0;
    for (int j : mesh_->neighbors(i)) {
        if (j == exclude || !detail::finite3(positions + 3 * j)) continue;
        if (predict_from(j, i, positions, &one, exclude, weighted ? &res : nullptr)) {
            const double w = weighted ? 1.0 / (floor2_ + res) : 1.0;
            sum += w * one;
            wsum += w;
            ++n;
        }
    }
    if (n > 0) *out = sum / wsum;
    return n;
}

void LocalPredictor::predict_many(std::size_t n, const int* targets, const double* const* positions,
                                  Eigen::Vector3d* out, int* counts, int exclude) const {
    if (method_ == FrameMethod::kFit) return predict_fits(n, targets, positions, out, counts, exclude);
    for (std::size_t k = 0; k < n; ++k) counts[k] = predict(targets[k], positions[k], &out[k], exclude);
}

int LocalPredictor::predict_fit(int i, const double* positions, Eigen::Vector3d* out, int exclude) const {
    int count = 0;
    predict_fits(1, &i, &positions, out, &count, exclude);
    return count;
}

int LocalPredictor::predict(int i, const double* positions, Eigen::Vector3d* out, NeighborFits* fits) const {
    const std::size_t deg = mesh_->neighbors(static_cast<std::size_t>(i)).size();
    fits->rotation.resize(deg);
    fits->ok.assign(deg, 0);
    if (method_ != FrameMethod::kFit) return predict(i, positions, out);
    int count = 0;
    predict_fits(1, &i, &positions, out, &count, -1, fits);
    return count;
}

// predict for "fit" frames on the flat neighbor arrays: per neighbor j,
// predict_from(j, i) with the fit's sums gathered in one pass, and the
// residual of the weights from its moments (as predict_all computes it).
void LocalPredictor::predict_fits(std::size_t n, const int* targets, const double* const* positions,
                                  Eigen::Vector3d* out, int* counts, int exclude, NeighborFits* fits) const {
    const bool weighted = weighting_ == NeighborWeighting::kResidual;
    const RowMatrixX3d& mesh_ref = mesh_->reference();
    // First the sums of every fit that the n estimates need (target k's
    // neighbors j in order, then the next target's), then the fits four at
    // a time (detail::fit_rotations: FitSums::fit's rotations bit for bit,
    // in full batches when the estimates are many), then each target's
    // estimate from its fits in neighbor order, as one at a time. Where the
    // target is missing from its positions, j's sums are those of its
    // present neighborhood whatever the target: estimates of several missing
    // markers of one frame (the labeling's probes) share them, and the fit.
    struct Entry {
        FitSums fs;
        std::size_t k, fit;  // fit: its rotation's index
        int j, q;            // j: q-th neighbor of target k
        bool shared;         // the target is missing: fs is j's present neighborhood's
    };
    // The thread's buffers, looked up once (in a shared library each lookup is a call).
    struct Buffers {
        Scratch<Entry> entries;
        Scratch<Eigen::Matrix3d> h, r;
        Scratch<double> bound;
        Scratch<std::uint8_t> ok;
    };
    thread_local Buffers tls;
    Buffers& buf = tls;
    const FlatMesh g{mesh_->num_markers(), first_.data(), flat_.data(), offsets_.data()};
    std::size_t most = 0;
    for (std::size_t k = 0; k < n; ++k) most += mesh_->neighbors(static_cast<std::size_t>(targets[k])).size();
    Entry* const entries = buf.entries.get(most);
    Eigen::Matrix3d* const hs = buf.h.get(most);
    Eigen::Matrix3d* const rs = buf.r.get(most);
    double* const bounds = buf.bound.get(most);
    std::uint8_t* const ok = buf.ok.get(most);
    std::size_t used = 0, fitted = 0;
    // The entries of the estimates from the same positions as estimate k (consecutive ones).
    std::size_t same_positions = 0;
    for (std::size_t k = 0; k < n; ++k) {
        const int i = targets[k];
        const double* const p = positions[k];
        if (k == 0 || positions[k - 1] != p) same_positions = used;
        const bool shared = !detail::finite3(p + 3 * i);
        const std::vector<int>& nbs = mesh_->neighbors(static_cast<std::size_t>(i));
        for (std::size_t q = 0; q < nbs.size(); ++q) {
            const int j = nbs[q];
            if (j == exclude || !detail::finite3(p + 3 * j)) continue;
            Entry& e = entries[used];
            std::size_t same = used;
            if (shared)
                for (std::size_t u = same_positions; u < used && same == used; ++u)
                    if (entries[u].shared && entries[u].j == j) same = u;
            if (same < used) {
                e.fs = entries[same].fs;
                e.fit = entries[same].fit;
            } else {
                e.fs = sums_without(g, static_cast<std::size_t>(j), p, i, exclude);
                if (e.fs.used < 2) continue;
                e.fit = fitted;
                hs[fitted] = e.fs.h;
                bounds[fitted] = 0.5 * (e.fs.aa + e.fs.bb);
                ++fitted;
            }
            e.k = k;
            e.j = j;
            e.q = static_cast<int>(q);
            e.shared = shared;
            ++used;
        }
    }
    detail::fit_rotations(fitted, hs, bounds, rs, ok);
    if (fits)
        for (std::size_t q = 0; q < used; ++q)
            if (ok[entries[q].fit]) {
                fits->rotation[static_cast<std::size_t>(entries[q].q)] = rs[entries[q].fit];
                fits->ok[static_cast<std::size_t>(entries[q].q)] = 1;
            }
    for (std::size_t k = 0, q = 0; k < n; ++k) {
        const int i = targets[k];
        const double* const p = positions[k];
        double sum[3] = {0.0, 0.0, 0.0}, wsum = 0.0;
        int count = 0;
        for (; q < used && entries[q].k == k; ++q) {
            if (!ok[entries[q].fit]) continue;
            const FitSums& fs = entries[q].fs;
            const int j = entries[q].j;
            const double* pj = p + 3 * j;
            const Eigen::Matrix3d& r = rs[entries[q].fit];
            // Centroids of j and its usable neighbors (j's own offset is 0).
            const double inv = 1.0 / (fs.used + 1);
            double ca[3], cb[3], v[3];
            for (int c = 0; c < 3; ++c) {
                ca[c] = fs.sa[c] * inv;
                cb[c] = fs.sb[c] * inv;
                v[c] = mesh_ref(i, c) - mesh_ref(j, c) - ca[c];
            }
            double w = 1.0;
            if (weighted) {
                // Mean squared residual of the fit about the centroids.
                double e2 = 0.0;
                for (int c = 0; c < 3; ++c) {
                    const double e = cb[c] - (r(c, 0) * ca[0] + r(c, 1) * ca[1] + r(c, 2) * ca[2]);
                    e2 += e * e;
                }
                const double ss = fs.bb + fs.aa - 2.0 * fs.h.cwiseProduct(r.transpose()).sum() - (fs.used + 1) * e2;
                w = 1.0 / (floor2_ + std::max(ss, 0.0) * inv);
            }
            for (int c = 0; c < 3; ++c)
                sum[c] += w * (pj[c] + cb[c] + (r(c, 0) * v[0] + r(c, 1) * v[1] + r(c, 2) * v[2]));
            wsum += w;
            ++count;
        }
        counts[k] = count;
        if (count > 0) out[k] = Eigen::Vector3d(sum[0], sum[1], sum[2]) / wsum;
    }
}

void LocalPredictor::predict_all(const double* positions, double* out, int* counts, const std::uint8_t* want,
                                 bool target_in_frames) const {
    const std::size_t m = mesh_->num_markers();
    std::fill(out, out + 3 * m, kNaN);
    std::fill(counts, counts + m, 0);
    if (method_ != FrameMethod::kFit) {
        // Lipman frames are cheap: marker by marker (the target never in them).
        for (std::size_t i = 0; i < m; ++i) {
            if (want && !want[i]) continue;
            Eigen::Vector3d p;
            counts[i] = predict(static_cast<int>(i), positions, &p);
            if (counts[i] > 0) Eigen::Map<Eigen::Vector3d>(out + 3 * i) = p;
        }
        return;
    }
    if (target_in_frames) {
        predict_all_in_frames(positions, out, counts, want);
        return;
    }
    const bool weighted = weighting_ == NeighborWeighting::kResidual;
    // Per marker j: the sums of its present neighbors once, then for each
    // neighbor i to predict, the fit without i from them by a rank-one
    // downdate (exactly predict_from(j, i)); where i is missing, the fit of
    // all of them. The centroids never hold i. First every neighborhood's
    // sums and the cross-covariances of the fits it needs, then the fits
    // four at a time (detail::fit_rotations, the same rotations bit for
    // bit), then the predictions from them, on plain arrays in a fixed
    // order of operations (that of predict_frames4_leave_out's lanes).
    // cur and present: the current offsets from j and whether they are
    // there, beside the reference offsets (at first_[j] + t).
    thread_local std::vector<double> sum, wsum, cur, bound;
    thread_local std::vector<FitSums> sums;
    thread_local std::vector<int> full;    // per j: the index of the fit of all its neighbors, or -1
    thread_local std::vector<int> fit_of;  // per (j, t) at first_[j] + t: the index of the fit without t, or -1
    thread_local std::vector<std::uint8_t> present, ok, needed;
    thread_local std::vector<Eigen::Matrix3d> hs, rs;
    sum.assign(3 * m, 0.0);
    wsum.assign(m, 0.0);
    cur.resize(offsets_.size());
    present.resize(flat_.size());
    sums.resize(m);
    full.assign(m, -1);
    fit_of.assign(flat_.size(), -1);
    needed.assign(m, 0);
    hs.clear();
    bound.clear();
    const FlatMesh g{m, first_.data(), flat_.data(), offsets_.data()};
    for (std::size_t j = 0; j < m; ++j) {
        if (!gather_sums(g, j, positions, want, cur.data(), present.data(), &sums[j])) continue;
        needed[j] = 1;
        const FitSums& fs = sums[j];
        const int* nb = flat_.data() + first_[j];
        const double* ref = offsets_.data() + 3 * static_cast<std::size_t>(first_[j]);
        const int deg = first_[j + 1] - first_[j];
        for (int t = 0; t < deg; ++t) {
            if (want && !want[nb[t]]) continue;
            const std::size_t at = static_cast<std::size_t>(first_[j] + t);
            if (present[at]) {
                if (fs.used - 1 < 2) continue;
                const double* a = ref + 3 * t;
                const double* b = cur.data() + 3 * at;
                fit_of[at] = static_cast<int>(hs.size());
                Eigen::Matrix3d& h = hs.emplace_back();
                for (int c = 0; c < 3; ++c)
                    for (int r = 0; r < 3; ++r) h(r, c) = fs.h(r, c) - a[r] * b[c];
                bound.push_back(0.5 * ((fs.aa - (a[0] * a[0] + a[1] * a[1] + a[2] * a[2])) +
                                       (fs.bb - (b[0] * b[0] + b[1] * b[1] + b[2] * b[2]))));
            } else {
                if (fs.used < 2) continue;
                if (full[j] < 0) {
                    full[j] = static_cast<int>(hs.size());
                    hs.push_back(fs.h);
                    bound.push_back(0.5 * (fs.aa + fs.bb));
                }
                fit_of[at] = full[j];
            }
        }
    }
    rs.resize(hs.size());
    ok.resize(hs.size());
    detail::fit_rotations(hs.size(), hs.data(), bound.data(), rs.data(), ok.data());
    for (std::size_t j = 0; j < m; ++j) {
        if (!needed[j]) continue;
        const double* pj = positions + 3 * j;
        const int* nb = flat_.data() + first_[j];
        const double* ref = offsets_.data() + 3 * static_cast<std::size_t>(first_[j]);
        const int deg = first_[j + 1] - first_[j];
        const FitSums& fs = sums[j];
        for (int t = 0; t < deg; ++t) {
            const std::size_t at = static_cast<std::size_t>(first_[j] + t);
            const int k = fit_of[at];
            if (k < 0 || !ok[static_cast<std::size_t>(k)]) continue;
            const int i = nb[t];
            const bool here = present[at];
            const double* a = ref + 3 * t;
            const double* b = cur.data() + 3 * at;
            // The fit of j's neighbors other than i: the sums without i.
            const int n = fs.used - here;
            // (A reference, not a copy: copying 3 x 3 matrices here stalled
            // the loads that followed them.)
            const Eigen::Matrix3d& r = rs[static_cast<std::size_t>(k)];
            // Centroids of j and its usable neighbors (j's own offset is 0).
            double ca[3], cb[3], v[3];
            const double inv = 1.0 / (n + 1);
            for (int c = 0; c < 3; ++c) {
                ca[c] = (here ? fs.sa[c] - a[c] : fs.sa[c]) * inv;
                cb[c] = (here ? fs.sb[c] - b[c] : fs.sb[c]) * inv;
                v[c] = a[c] - ca[c];
            }
            double w = 1.0;
            if (weighted) {
                // Mean squared residual of the fit about the centroids, from
                // the moments: trace(hi r) with hi the fit's cross-covariance.
                const double trace_hr = hs[static_cast<std::size_t>(k)].cwiseProduct(r.transpose()).sum();
                const double aai = here ? fs.aa - (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]) : fs.aa;
                const double bbi = here ? fs.bb - (b[0] * b[0] + b[1] * b[1] + b[2] * b[2]) : fs.bb;
                double e2 = 0.0;
                for (int c = 0; c < 3; ++c) {
                    const double e = cb[c] - (r(c, 0) * ca[0] + r(c, 1) * ca[1] + r(c, 2) * ca[2]);
                    e2 = c == 0 ? e * e : e2 + e * e;
                }
                const double ss = bbi + aai - 2.0 * trace_hr - (n + 1) * e2;
                w = 1.0 / (floor2_ + std::max(ss, 0.0) * inv);
            }
            for (int c = 0; c < 3; ++c) {
                const double est = pj[c] + cb[c] + (r(c, 0) * v[0] + r(c, 1) * v[1] + r(c, 2) * v[2]);
                sum[3 * static_cast<std::size_t>(i) + static_cast<std::size_t>(c)] += w * est;
            }
            wsum[static_cast<std::size_t>(i)] += w;
            ++counts[i];
        }
    }
    for (std::size_t i = 0; i < m; ++i)
        if (counts[i] > 0)
            for (std::size_t c = 0; c < 3; ++c) out[3 * i + c] = sum[3 * i + c] / wsum[i];
}

// The loop of predict_all for one fit per neighborhood (the target among
// j's neighbors, only the centroids without it), on plain arrays: the
// arithmetic of the Eigen loop it replaced, in the same order and bit for
// bit, at about half its cost outside the fits. Called from predict_all
// (outputs cleared).
void LocalPredictor::predict_all_in_frames(const double* positions, double* out, int* counts,
                                           const std::uint8_t* want) const {
    const std::size_t m = mesh_->num_markers();
    const bool weighted = weighting_ == NeighborWeighting::kResidual;
    // cur and present: the current offsets from j and whether they are
    // there, beside the reference offsets (at first_[j] + t).
    thread_local std::vector<double> cur, bound;
    thread_local std::vector<std::uint8_t> present, ok;
    thread_local std::vector<FitSums> sums;
    thread_local std::vector<Eigen::Matrix3d> hs, rs;
    thread_local std::vector<int> fit_of;  // per j: its fit's index in hs, or -1
    cur.resize(offsets_.size());
    present.resize(flat_.size());
    sums.resize(m);
    fit_of.assign(m, -1);
    hs.clear();
    bound.clear();
    // First the sums of every neighborhood, then its fits four at a time
    // (detail::fit_rotations, the same rotations bit for bit), then the
    // predictions from them.
    const FlatMesh g{m, first_.data(), flat_.data(), offsets_.data()};
    for (std::size_t j = 0; j < m; ++j) {
        if (!gather_sums(g, j, positions, want, cur.data(), present.data(), &sums[j])) continue;
        const FitSums& fs = sums[j];
        if (fs.used < 2) continue;
        fit_of[j] = static_cast<int>(hs.size());
        hs.push_back(fs.h);
        bound.push_back(0.5 * (fs.aa + fs.bb));
    }
    rs.resize(hs.size());
    ok.resize(hs.size());
    detail::fit_rotations(hs.size(), hs.data(), bound.data(), rs.data(), ok.data());
    // trace(h r) of each neighborhood's fit, for the residual weights.
    thread_local std::vector<double> full_trace;
    full_trace.assign(m, 0.0);
    if (weighted)
        for (std::size_t j = 0; j < m; ++j)
            if (fit_of[j] >= 0 && ok[static_cast<std::size_t>(fit_of[j])])
                full_trace[j] = sums[j].h.cwiseProduct(rs[static_cast<std::size_t>(fit_of[j])].transpose()).sum();
    // Per target i, the estimates of the neighborhoods it belongs to, summed
    // in ascending j (the order in which they were added to i's sums when
    // the loop ran over j), in registers rather than in memory.
    for (std::size_t i = 0; i < m; ++i) {
        if (want && !want[i]) continue;
        double sum[3] = {0.0, 0.0, 0.0}, wsum = 0.0;
        int count = 0;
        for (int q = into_first_[i]; q < into_first_[i + 1]; ++q) {
            const std::size_t j = static_cast<std::size_t>(into_j_[static_cast<std::size_t>(q)]);
            if (fit_of[j] < 0 || !ok[static_cast<std::size_t>(fit_of[j])]) continue;
            const std::size_t at = static_cast<std::size_t>(into_flat_[static_cast<std::size_t>(q)]);
            const double* pj = positions + 3 * j;
            const FitSums& fs = sums[j];
            const Eigen::Matrix3d& r = rs[static_cast<std::size_t>(fit_of[j])];
            const bool here = present[at];
            const double* a = offsets_.data() + 3 * at;
            const double* b = cur.data() + 3 * at;
            const int n = fs.used - here;
            if (n < 2) continue;
            double ca[3], cb[3], v[3];
            const double inv = 1.0 / (n + 1);
            for (int c = 0; c < 3; ++c) {
                ca[c] = (here ? fs.sa[c] - a[c] : fs.sa[c]) * inv;
                cb[c] = (here ? fs.sb[c] - b[c] : fs.sb[c]) * inv;
                v[c] = a[c] - ca[c];
            }
            double w = 1.0;
            if (weighted) {
                const double ra[3] = {r(0, 0) * a[0] + r(0, 1) * a[1] + r(0, 2) * a[2],
                                      r(1, 0) * a[0] + r(1, 1) * a[1] + r(1, 2) * a[2],
                                      r(2, 0) * a[0] + r(2, 1) * a[1] + r(2, 2) * a[2]};
                const double trace_hr =
                        here ? full_trace[j] - (b[0] * ra[0] + b[1] * ra[1] + b[2] * ra[2]) : full_trace[j];
                const double aai = here ? fs.aa - (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]) : fs.aa;
                const double bbi = here ? fs.bb - (b[0] * b[0] + b[1] * b[1] + b[2] * b[2]) : fs.bb;
                double e2 = 0.0;
                for (int c = 0; c < 3; ++c) {
                    const double e = cb[c] - (r(c, 0) * ca[0] + r(c, 1) * ca[1] + r(c, 2) * ca[2]);
                    e2 += e * e;
                }
                const double ss = bbi + aai - 2.0 * trace_hr - (n + 1) * e2;
                w = 1.0 / (floor2_ + std::max(ss, 0.0) * inv);
            }
            for (int c = 0; c < 3; ++c)
                sum[c] += w * (pj[c] + cb[c] + (r(c, 0) * v[0] + r(c, 1) * v[1] + r(c, 2) * v[2]));
            wsum += w;
            ++count;
        }
        counts[i] += count;
        if (counts[i] > 0)
            for (std::size_t c = 0; c < 3; ++c) out[3 * i + c] = sum[c] / wsum;
    }
}

LocalCoordinates local_coordinates(const Take& take, const MarkerMesh& mesh, FrameMethod method) {
    check_coordinates(take, "local_coordinates");
    const std::vector<int> cols = mesh_to_take_columns(mesh, take);
    LocalPredictor pred(mesh, method);
    LocalCoordinates out;
    for (std::size_t i = 0; i < mesh.num_markers(); ++i)
        for (int j : mesh.neighbors(i)) out.edges.emplace_back(static_cast<int>(i), j);
    const std::size_t e = out.edges.size();
    out.values.assign(take.num_frames() * e * 3, kNaN);
    std::vector<double> pos;
    for (std::size_t f = 0; f < take.num_frames(); ++f) {
        detail::gather_frame(take, cols, f, pos);
        int last_i = -1;
        bool ok = false;
        Eigen::Matrix3d to_local;
        for (std::size_t k = 0; k < e; ++k) {
            const auto [i, j] = out.edges[k];
            if (i != last_i) {
                last_i = i;
                Eigen::Matrix3d r;
                ok = pred.relative_rotation(i, pos.data(), &r);
                to_local = r.transpose();
            }
            if (!ok || !detail::finite3(pos.data() + 3 * j)) continue;
            const Eigen::Vector3d v = to_local * (row(pos.data(), j) - row(pos.data(), i));
            for (int c = 0; c < 3; ++c) out.values[(f * e + k) * 3 + c] = v(c);
        }
    }
    return out;
}

}  // namespace facecap_pcl
