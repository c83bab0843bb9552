// Fixed-width SIMD lane vectors for the rasterizer's tile loops (internal to splat/).
//
// A Vec<E, N> holds N lanes of E as N / P native vectors of P lanes each, P the lanes of E the target's widest
// vector register holds (AVX-512: 64 bytes, AVX/AVX2: 32, otherwise 16). Arithmetic, comparisons and selects run
// part by part, so GCC emits whole-register instructions on every target. (GCC lowers vector-extension types wider
// than the target's registers poorly: a 16-float comparison or `m ? a : b` on AVX2 becomes 16 scalar comparisons
// through memory, which made the tile loops several times slower there than on AVX-512.)
//
// Comparisons give masks (Vec of the signed integers of E's width, all ones or zero per lane) that select() takes.
// The third parameter fixes the native width, so tests can instantiate every layout on any machine.
#pragma once

#include <cstddef>
#include <cstdint>
#include <cstring>
#include <type_traits>
#include <utility>
#ifdef __AVX512F__
#include <immintrin.h>
#endif

namespace mvhr::splat::lanes {

#if defined(__AVX512F__)
inline constexpr std::size_t kNativeBytes = 64;
#elif defined(__AVX__)
inline constexpr std::size_t kNativeBytes = 32;
#else
inline constexpr std::size_t kNativeBytes = 16;
#endif

template <class E>
using IntOf = std::conditional_t<sizeof(E) == 8, std::int64_t, std::int32_t>;

template <class E, int N, std::size_t B = kNativeBytes>
struct Vec {
  static_assert(N >= 1 && (N & (N - 1)) == 0, "lane counts are powers of two");
  using value_type = E;
  static constexpr int kLanes = N;
  static constexpr std::size_t kNative = B;
  static constexpr int kPartLanes = int(B / sizeof(E)) < N ? int(B / sizeof(E)) : N;
  static constexpr int kParts = N / kPartLanes;
  typedef E Part __attribute__((vector_size(std::size_t(kPartLanes) * sizeof(E))));
  Part p[kParts];

  E operator[](int l) const { return p[l / kPartLanes][l % kPartLanes]; }
};

template <class V>
using MaskOf = Vec<IntOf<typename V::value_type>, V::kLanes, V::kNative>;

template <class V>
[[gnu::always_inline]] inline V broadcast(typename V::value_type x) {
  V r;
  for (int i = 0; i < V::kParts; ++i) r.p[i] = typename V::Part{} + x;
  return r;
}

template <class V, class S>
[[gnu::always_inline]] inline V load(const S* src) {
  static_assert(sizeof(V) == sizeof(typename V::value_type) * V::kLanes);
  V v;
  std::memcpy(&v, src, sizeof(V));
  return v;
}
template <class V, class S>
[[gnu::always_inline]] inline void store(S* dst, const V& v) {
  std::memcpy(dst, &v, sizeof(V));
}
// Lane l = l.
template <class V>
[[gnu::always_inline]] inline V iota() {
  typename V::value_type a[V::kLanes];
  for (int l = 0; l < V::kLanes; ++l) a[l] = typename V::value_type(l);
  return load<V>(a);
}

#define MVHR_LANES_BINARY(op)                                                                                \
  template <class E, int N, std::size_t B>                                                                   \
  [[gnu::always_inline]] inline Vec<E, N, B> operator op(const Vec<E, N, B>& a, const Vec<E, N, B>& b) {     \
    Vec<E, N, B> r;                                                                                          \
    for (int i = 0; i < Vec<E, N, B>::kParts; ++i) r.p[i] = a.p[i] op b.p[i];                                \
    return r;                                                                                                \
  }                                                                                                          \
  template <class E, int N, std::size_t B>                                                                   \
  [[gnu::always_inline]] inline Vec<E, N, B> operator op(const Vec<E, N, B>& a, std::type_identity_t<E> s) { \
    return a op broadcast<Vec<E, N, B>>(s);                                                                  \
  }                                                                                                          \
  template <class E, int N, std::size_t B>                                                                   \
  [[gnu::always_inline]] inline Vec<E, N, B> operator op(std::type_identity_t<E> s, const Vec<E, N, B>& a) { \
    return broadcast<Vec<E, N, B>>(s) op a;                                                                  \
  }                                                                                                          \
  template <class E, int N, std::size_t B>                                                                   \
  [[gnu::always_inline]] inline Vec<E, N, B>& operator op##=(Vec<E, N, B>& a, const Vec<E, N, B>& b) {       \
    return a = a op b;                                                                                       \
  }
MVHR_LANES_BINARY(+)
MVHR_LANES_BINARY(-)
MVHR_LANES_BINARY(*)
MVHR_LANES_BINARY(/)
MVHR_LANES_BINARY(&)
MVHR_LANES_BINARY(|)
#undef MVHR_LANES_BINARY

#define MVHR_LANES_COMPARE(op)                                                                                       \
  template <class E, int N, std::size_t B>                                                                           \
  [[gnu::always_inline]] inline MaskOf<Vec<E, N, B>> operator op(const Vec<E, N, B>& a, const Vec<E, N, B>& b) {     \
    MaskOf<Vec<E, N, B>> r;                                                                                          \
    for (int i = 0; i < Vec<E, N, B>::kParts; ++i) r.p[i] = a.p[i] op b.p[i];                                        \
    return r;                                                                                                        \
  }                                                                                                                  \
  template <class E, int N, std::size_t B>                                                                           \
  [[gnu::always_inline]] inline MaskOf<Vec<E, N, B>> operator op(const Vec<E, N, B>& a, std::type_identity_t<E> s) { \
    return a op broadcast<Vec<E, N, B>>(s);                                                                          \
  }
MVHR_LANES_COMPARE(<)
MVHR_LANES_COMPARE(<=)
MVHR_LANES_COMPARE(>)
MVHR_LANES_COMPARE(>=)
MVHR_LANES_COMPARE(==)
MVHR_LANES_COMPARE(!=)
#undef MVHR_LANES_COMPARE

template <class E, int N, std::size_t B>
[[gnu::always_inline]] inline Vec<E, N, B> operator-(const Vec<E, N, B>& a) {
  Vec<E, N, B> r;
  for (int i = 0; i < Vec<E, N, B>::kParts; ++i) r.p[i] = -a.p[i];
  return r;
}
template <class E, int N, std::size_t B>
[[gnu::always_inline]] inline Vec<E, N, B> operator~(const Vec<E, N, B>& a) {
  Vec<E, N, B> r;
  for (int i = 0; i < Vec<E, N, B>::kParts; ++i) r.p[i] = ~a.p[i];
  return r;
}

// Per lane: m ? a : b (m all ones or zero).
template <class V>
[[gnu::always_inline]] inline V select(const MaskOf<V>& m, const V& a, const V& b) {
  V r;
  for (int i = 0; i < V::kParts; ++i) r.p[i] = m.p[i] ? a.p[i] : b.p[i];
  return r;
}

// Whether any lane of a mask is set: the parts OR-ed together, then one test (AVX-512) or 64-bit words OR-ed.
template <class M>
[[gnu::always_inline]] inline bool any(const M& m) {
  typename M::Part a = m.p[0];
  for (int i = 1; i < M::kParts; ++i) a |= m.p[i];
#ifdef __AVX512F__
  if constexpr (sizeof(a) == 64) return _mm512_test_epi32_mask(__m512i(a), __m512i(a)) != 0;
#endif
  std::uint64_t w[sizeof(a) / 8];
  std::memcpy(w, &a, sizeof(a));
  std::uint64_t r = 0;
  for (std::size_t i = 0; i < sizeof(a) / 8; ++i) r |= w[i];
  return r != 0;
}

template <class V>
using HalfOf = Vec<typename V::value_type, V::kLanes / 2, V::kNative>;
template <class V>
using DoubleOf = Vec<typename V::value_type, V::kLanes * 2, V::kNative>;

namespace detail {
template <class Out, class In, std::size_t... I>
[[gnu::always_inline]] inline Out shuffle1(const In& a, std::index_sequence<I...>) {
  return __builtin_shufflevector(a, a, int(I)...);
}
template <class Out, class In, std::size_t... I>
[[gnu::always_inline]] inline Out shuffle2(const In& a, const In& b, std::index_sequence<I...>) {
  return __builtin_shufflevector(a, b, int(I)...);
}
template <std::size_t Off, std::size_t... I>
constexpr std::index_sequence<(Off + I)...> offset(std::index_sequence<I...>) {
  return {};
}
}  // namespace detail

// Lanes 0..N/2−1 and N/2..N−1 of v.
template <class V>
[[gnu::always_inline]] inline HalfOf<V> lower(const V& v) {
  HalfOf<V> h;
  if constexpr (V::kParts == 1) {
    h.p[0] = detail::shuffle1<typename HalfOf<V>::Part>(v.p[0], std::make_index_sequence<V::kLanes / 2>{});
  } else {
    for (int i = 0; i < V::kParts / 2; ++i) h.p[i] = v.p[i];
  }
  return h;
}
template <class V>
[[gnu::always_inline]] inline HalfOf<V> upper(const V& v) {
  HalfOf<V> h;
  if constexpr (V::kParts == 1) {
    h.p[0] = detail::shuffle1<typename HalfOf<V>::Part>(
        v.p[0], detail::offset<V::kLanes / 2>(std::make_index_sequence<V::kLanes / 2>{}));
  } else {
    for (int i = 0; i < V::kParts / 2; ++i) h.p[i] = v.p[V::kParts / 2 + i];
  }
  return h;
}
// a's lanes, then b's.
template <class H>
[[gnu::always_inline]] inline DoubleOf<H> concat(const H& a, const H& b) {
  using V = DoubleOf<H>;
  V v;
  if constexpr (V::kParts == 1) {
    v.p[0] = detail::shuffle2<typename V::Part>(a.p[0], b.p[0], std::make_index_sequence<V::kLanes>{});
  } else {
    for (int i = 0; i < H::kParts; ++i) {
      v.p[i] = a.p[i];
      v.p[H::kParts + i] = b.p[i];
    }
  }
  return v;
}

// Sum of the lanes in a fixed pairwise order: the upper half added to the lower, N → N/2 → … → 1.
template <class V>
[[gnu::always_inline]] inline typename V::value_type sum(const V& v) {
  if constexpr (V::kLanes == 2) {
    return v[0] + v[1];
  } else {
    return sum(lower(v) + upper(v));
  }
}

namespace detail {
// Lane l of the lower result: l & K ? b[l − K] : a[l]; of the upper: l & K ? b[l] : a[l + K] (b's lanes numbered
// from P in a two-operand shuffle of P-lane parts).
template <int K, int P, std::size_t... L>
constexpr std::index_sequence<((L & K) ? std::size_t(P) + L - K : L)...> swap_lo(std::index_sequence<L...>) {
  return {};
}
template <int K, int P, std::size_t... L>
constexpr std::index_sequence<((L & K) ? std::size_t(P) + L : L + K)...> swap_hi(std::index_sequence<L...>) {
  return {};
}
}  // namespace detail

// Exchanges the off-diagonal K × K blocks of a and b: lane l of a takes b[l − K] where l & K, lane l of b takes
// a[l + K] where not. K = N/2, N/4, …, 1 in turn on the right pairs of rows transposes (transpose()).
template <int K, class V>
[[gnu::always_inline]] inline void swap_blocks(V& a, V& b) {
  constexpr int P = V::kPartLanes;
  V lo, hi;
  if constexpr (K >= P) {  // whole parts: part distance K / P
    constexpr int d = K / P;
    for (int i = 0; i < V::kParts; ++i) {
      lo.p[i] = (i & d) ? b.p[i - d] : a.p[i];
      hi.p[i] = (i & d) ? b.p[i] : a.p[i + d];
    }
  } else {
    for (int i = 0; i < V::kParts; ++i) {
      lo.p[i] =
          detail::shuffle2<typename V::Part>(a.p[i], b.p[i], detail::swap_lo<K, P>(std::make_index_sequence<P>{}));
      hi.p[i] =
          detail::shuffle2<typename V::Part>(a.p[i], b.p[i], detail::swap_hi<K, P>(std::make_index_sequence<P>{}));
    }
  }
  a = lo;
  b = hi;
}

// N × N transpose of N lane vectors: lane l of m[r] becomes lane r of m[l].
template <class V>
[[gnu::always_inline]] inline void transpose(V* m) {
  constexpr int N = V::kLanes;
  auto level = [&]<int K>() {
    for (int i = 0; i < N; ++i)
      if (!(i & K)) swap_blocks<K>(m[i], m[i + K]);
  };
  if constexpr (N >= 16) level.template operator()<8>();
  if constexpr (N >= 8) level.template operator()<4>();
  if constexpr (N >= 4) level.template operator()<2>();
  if constexpr (N >= 2) level.template operator()<1>();
  static_assert(N <= 16, "transpose: at most 16 lanes");
}

}  // namespace mvhr::splat::lanes
