/* scrbench report: sortable tables, row filters, class toggles. No dependencies, nothing loaded. */
"use strict";
(function () {
  function sortKey(row, index) {
    const cell = row.cells[index];
    if (!cell) { return ""; }
    return cell.dataset.sort !== undefined ? cell.dataset.sort : cell.textContent.trim();
  }

  function asNumber(text) {
    if (text === "") { return null; }
    const value = Number(text);
    return Number.isNaN(value) ? undefined : value;
  }

  function sortTable(table, index, header) {
    const body = table.tBodies[0];
    const ascending = header.getAttribute("aria-sort") !== "ascending";
    table.querySelectorAll("thead th[aria-sort]").forEach(function (th) { th.removeAttribute("aria-sort"); });
    header.setAttribute("aria-sort", ascending ? "ascending" : "descending");
    const rows = Array.from(body.rows).map(function (row, position) {
      return { row: row, key: sortKey(row, index), position: position };
    });
    const numeric = rows.every(function (r) { return asNumber(r.key) !== undefined; });
    rows.sort(function (a, b) {
      let order;
      if (numeric) {
        const x = asNumber(a.key), y = asNumber(b.key);
        if (x === null || y === null) {   // empty cells last, whichever the direction
          return (x === null) - (y === null) || a.position - b.position;
        }
        order = x === y ? 0 : (x < y ? -1 : 1);
      } else {
        order = a.key.localeCompare(b.key, undefined, { numeric: true, sensitivity: "base" });
      }
      return (ascending ? order : -order) || a.position - b.position;
    });
    rows.forEach(function (r) { body.appendChild(r.row); });
    if (table.repage) { table.repage(true); }
  }

  document.querySelectorAll("table.sortable").forEach(function (table) {
    if (!table.tHead || !table.tBodies.length) { return; }
    const headerRow = table.tHead.rows[table.tHead.rows.length - 1];
    Array.from(headerRow.cells).forEach(function (th, index) {
      if (th.classList.contains("nosort")) { return; }
      const button = document.createElement("button");
      button.type = "button";
      button.className = "sort";
      button.title = "sort by this column";
      while (th.firstChild) { button.appendChild(th.firstChild); }
      th.appendChild(button);
      button.addEventListener("click", function () { sortTable(table, index, th); });
    });
  });

  /* A table with data-page-size shows that many of its (matching) rows at a time, with a pager below
     it: a store's run list of thousands of rows stays one light page, filtered and sorted whole. */
  function paginate(table) {
    const size = Number(table.dataset.pageSize);
    if (!(size > 0)) { return; }
    const nav = document.createElement("nav");
    nav.className = "pager";
    nav.setAttribute("aria-label", "pages of the table " + table.id);
    const prev = document.createElement("button");
    const next = document.createElement("button");
    const status = document.createElement("span");
    prev.type = next.type = "button";
    prev.textContent = "previous";
    next.textContent = "next";
    prev.className = "pager-prev";
    next.className = "pager-next";
    status.className = "pager-status";
    status.setAttribute("aria-live", "polite");
    nav.append(prev, status, next);
    const holder = table.closest(".scroll") || table;
    holder.after(nav);
    let page = 0;
    table.repage = function (first) {
      if (first) { page = 0; }
      const rows = Array.from(table.tBodies).flatMap(function (body) { return Array.from(body.rows); });
      const matching = rows.filter(function (row) { return row.dataset.filtered !== "1"; });
      const pages = Math.max(1, Math.ceil(matching.length / size));
      page = Math.min(Math.max(page, 0), pages - 1);
      const shown = new Set(matching.slice(page * size, (page + 1) * size));
      rows.forEach(function (row) { row.hidden = !shown.has(row); });
      const from = matching.length ? page * size + 1 : 0;
      const to = Math.min((page + 1) * size, matching.length);
      status.textContent = "rows " + from + "–" + to + " of " + matching.length
        + (matching.length < rows.length ? " matching (" + rows.length + " in all)" : "")
        + ", page " + (page + 1) + " of " + pages;
      prev.disabled = page === 0;
      next.disabled = page >= pages - 1;
      nav.hidden = rows.length <= size;
    };
    prev.addEventListener("click", function () { page -= 1; table.repage(false); });
    next.addEventListener("click", function () { page += 1; table.repage(false); });
    table.repage(true);
  }

  /* What is shown after a filter or a sort: the page of a paginated table, else every matching row. */
  function refresh(table) {
    if (table.repage) { table.repage(true); return; }
    Array.from(table.tBodies).forEach(function (body) {
      Array.from(body.rows).forEach(function (row) { row.hidden = row.dataset.filtered === "1"; });
    });
  }

  document.querySelectorAll("table[data-page-size]").forEach(paginate);

  document.querySelectorAll("input[data-filter]").forEach(function (input) {
    const table = document.getElementById(input.dataset.filter);
    if (!table) { return; }
    input.addEventListener("input", function () {
      const query = input.value.trim().toLowerCase();
      Array.from(table.tBodies).forEach(function (body) {
        Array.from(body.rows).forEach(function (row) {
          row.dataset.filtered = query !== "" && !row.textContent.toLowerCase().includes(query) ? "1" : "";
        });
      });
      refresh(table);
    });
  });

  document.querySelectorAll("input[data-toggle]").forEach(function (box) {
    const target = document.getElementById(box.dataset.toggle);
    if (!target) { return; }
    const apply = function () { target.classList.toggle(box.dataset.toggleClass, box.checked); };
    box.addEventListener("change", apply);
    apply();
  });
})();
